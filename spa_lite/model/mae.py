"""MAE baseline (He et al. 2022): reconstruct the pixels of masked patches with a light ViT decoder.

The paper's Finding 5 compares SPA with MAE pre-trained on the same data; this module is that
baseline. It shares the encoder (and its masking and mask token) with SPA, so only the
decoder and the objective differ:

- every view of a sample is one image: ``batch["rgb"]`` [B, V, 3, H, W] → [B·V, 3, H, W];
- the encoder masks ``mask_ratio`` of the patches (MAE's per-sample shuffle, exact count),
  its mask token re-fills the masked positions, and a small ViT decoder (own width, fixed
  2-D sin-cos positions) predicts each patch's P·P·3 pixel values;
- the loss is the MSE on masked patches only, against the per-patch normalised pixels
  (``norm_pix_loss``, MAE's default and best setting) or the raw [0, 1] pixels.

Note on the mask token: MAE appends a decoder-side mask token after ``decoder_embed``; here the
encoder's own mask token passes through ``decoder_embed``. An affine map of a learnable vector
is again a learnable vector (decoder_dim ≤ encoder_dim), so the two are equivalent.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
import torch.nn as nn

from spa_lite.model.encoder import Block, ViTEncoder
from spa_lite.model.pos_embed import sincos_2d
from spa_lite.utils.validate import check_range


@dataclass
class MAEConfig:
    """MAE decoder and objective (MAE paper, Sec. 3 and Table 1)."""

    decoder_embed_dim: int = 128  # decoder token width (MAE ViT-B: 512)
    decoder_depth: int = 2  # decoder transformer blocks (MAE: 8)
    decoder_num_heads: int = 4  # decoder attention heads (MAE: 16)
    decoder_mlp_ratio: float = 4.0  # decoder MLP hidden width / decoder_embed_dim
    norm_pix_loss: bool = True  # target = per-patch normalised pixels (MAE's default)
    mask_ratio: float = 0.5  # share of patches masked (MAE paper 0.75; 0.5 here = SPA's, so the two differ in objective only)

    def __post_init__(self) -> None:
        check_range("decoder_embed_dim", self.decoder_embed_dim, 4, integer=True)
        check_range("decoder_depth", self.decoder_depth, 1, integer=True)
        check_range("decoder_num_heads", self.decoder_num_heads, 1, integer=True)
        if self.decoder_embed_dim % self.decoder_num_heads or self.decoder_embed_dim % 4:
            raise ValueError(f"decoder_embed_dim={self.decoder_embed_dim} must be divisible by "
                             f"decoder_num_heads={self.decoder_num_heads} and by 4")
        check_range("decoder_mlp_ratio", self.decoder_mlp_ratio, 0, lo_inclusive=False)
        # MAE reconstructs masked patches: with nothing masked there is no loss.
        check_range("mask_ratio", self.mask_ratio, 0.0, 1.0, lo_inclusive=False, hi_inclusive=False)


def patchify(images: torch.Tensor, p: int) -> torch.Tensor:
    """[B, 3, H, W] → [B, N, P·P·3], patches row-major, pixels (p, q, c) inside (MAE order)."""
    b, c, h, w = images.shape
    x = images.reshape(b, c, h // p, p, w // p, p)
    return torch.einsum("bchpwq->bhwpqc", x).reshape(b, (h // p) * (w // p), p * p * c)


def unpatchify(patches: torch.Tensor, p: int, gh: int, gw: int, c: int = 3) -> torch.Tensor:
    """[B, N, P·P·C] → [B, C, gh·P, gw·P] (inverse of :func:`patchify`)."""
    b = patches.shape[0]
    x = patches.reshape(b, gh, gw, p, p, c)
    return torch.einsum("bhwpqc->bchpwq", x).reshape(b, c, gh * p, gw * p)


class MAEModel(nn.Module):
    """Encoder + light decoder; ``forward(batch)`` returns the masked-patch MSE and PSNR."""

    ddp_find_unused_parameters = False  # every parameter takes part in every step

    def __init__(self, encoder: ViTEncoder, cfg: MAEConfig | None = None) -> None:
        super().__init__()
        self.encoder = encoder
        self.cfg = cfg = cfg or MAEConfig()
        if self.mask_ratio <= 0:
            raise ValueError(f"mask_ratio={self.mask_ratio} must be > 0 for MAE (the loss is on masked patches); "
                             f"allowed: (0, 1)")
        d_enc, p = encoder.embed_dim, encoder.patch_size
        self.decoder_embed = nn.Linear(d_enc, cfg.decoder_embed_dim)
        self.decoder_blocks = nn.ModuleList(
            Block(cfg.decoder_embed_dim, cfg.decoder_num_heads, cfg.decoder_mlp_ratio, 0.0)
            for _ in range(cfg.decoder_depth))
        self.decoder_norm = nn.LayerNorm(cfg.decoder_embed_dim, eps=1e-6)
        self.decoder_pred = nn.Linear(cfg.decoder_embed_dim, p * p * encoder.config.in_chans)
        for m in [self.decoder_embed, self.decoder_pred, *self.decoder_blocks.modules()]:
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)

    @property
    def mask_ratio(self) -> float:
        return self.cfg.mask_ratio

    def forward_decoder(self, cls: torch.Tensor, tokens: torch.Tensor, gh: int, gw: int) -> torch.Tensor:
        """[B, D] [CLS] and [B, N, D] tokens (masked = mask token) → [B, N, P·P·3] predictions."""
        x = self.decoder_embed(torch.cat([cls[:, None], tokens], dim=1))  # [B, 1+N, Dd]
        pos = sincos_2d(self.cfg.decoder_embed_dim, gh, gw, device=x.device).to(x.dtype)  # [N, Dd]
        x = torch.cat([x[:, :1], x[:, 1:] + pos[None]], dim=1)
        for blk in self.decoder_blocks:
            x = blk(x)
        return self.decoder_pred(self.decoder_norm(x))[:, 1:]  # drop [CLS]

    def forward(self, batch: dict[str, Any], generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        rgb = batch["rgb"]  # [B, V, 3, H, W]
        if rgb.ndim != 5:
            raise ValueError(f"batch['rgb'] must be [B, V, 3, H, W], got {tuple(rgb.shape)}")
        images = rgb.flatten(0, 1)  # [B·V, 3, H, W]
        enc = self.encoder.forward_encoder(images, mask_ratio=self.mask_ratio, generator=generator)
        gh, gw = enc["grid"]
        pred = self.forward_decoder(enc["cls"], enc["patch_tokens"], gh, gw).float()  # [B·V, N, P·P·3]
        mask = enc["mask"]  # [B·V, N], 1 = masked
        target = patchify(images.float(), self.encoder.patch_size)  # [B·V, N, P·P·3] in [0, 1]
        mean = target.mean(dim=-1, keepdim=True)
        std = (target.var(dim=-1, keepdim=True) + 1e-6).sqrt()
        if self.cfg.norm_pix_loss:
            # MAE's normalised-pixel target: each patch's pixels minus their mean over their std.
            per_patch = ((pred - (target - mean) / std) ** 2).mean(dim=-1)  # [B·V, N]
            pixels = pred * std + mean  # back to [0, 1] pixel units for PSNR
        else:
            per_patch = ((pred - target) ** 2).mean(dim=-1)
            pixels = pred
        n_masked = mask.sum()
        loss = (per_patch * mask).sum() / n_masked  # loss on masked patches only (MAE)
        with torch.no_grad():
            mse = (((pixels.clamp(0, 1) - target) ** 2).mean(dim=-1) * mask).sum() / n_masked
            psnr = -10.0 * torch.log10(mse.clamp_min(1e-10))
        return {"loss": loss, "loss/mae": loss.detach(), "metric/psnr": psnr,
                "metric/mask_ratio": n_masked.detach() / mask.numel()}

    @torch.no_grad()
    def reconstruct(self, images: torch.Tensor, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """For pictures: ``pred`` [B, 3, H, W] (visible patches pasted from the input) and ``mask`` [B, 1, H, W]."""
        enc = self.encoder.forward_encoder(images, mask_ratio=self.mask_ratio, generator=generator)
        gh, gw = enc["grid"]
        p = self.encoder.patch_size
        pred = self.forward_decoder(enc["cls"], enc["patch_tokens"], gh, gw).float()
        target = patchify(images.float(), p)
        if self.cfg.norm_pix_loss:
            pred = pred * (target.var(-1, keepdim=True) + 1e-6).sqrt() + target.mean(-1, keepdim=True)
        m = enc["mask"][..., None]  # [B, N, 1]
        pasted = pred.clamp(0, 1) * m + target * (1 - m)
        mask_img = unpatchify(m.expand(-1, -1, p * p), p, gh, gw, c=1)
        return {"pred": unpatchify(pasted, p, gh, gw), "mask": mask_img}


__all__ = ["MAEConfig", "MAEModel", "patchify", "unpatchify"]
