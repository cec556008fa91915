"""Plain ViT encoder with MAE-style random masking and DPT-style [CLS] read-out (paper Sec. 2.1).

Conventions (written once, here):
- Images enter as float RGB in [0, 1], shape [B, 3, H, W]; the encoder normalises them
  with ImageNet mean/std itself, so every caller passes the same thing.
- ``mask`` is [B, N] with 0 = keep, 1 = masked (MAE's convention).
- Patch tokens are row-major over the (H/P, W/P) grid.
- Position embeddings are fixed 2-D sin-cos, recomputed for any input size that is a
  multiple of the patch size, so downstream code may feed 64–224 px images.

Downstream API (what probes and policies rely on)::

    enc = spa_lite.load_encoder("runs/spa_tiny")      # frozen, eval, masking off
    out = enc.forward_features(images)                # {"cls": [B, D], "patch_tokens": [B, N, D]}
    grid = enc.readout_map(images)                    # [B, 2D, H/P, W/P]  ([CLS] ‖ patch)
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.nn as nn
import torch.nn.functional as F

from spa_lite.model.pos_embed import sincos_2d
from spa_lite.utils.validate import check_range
from spa_lite.utils.config import from_preset

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass
class EncoderConfig:
    """ViT encoder hyper-parameters (timm / MAE vocabulary)."""

    img_size: int = 64  # default input side in px (any multiple of patch_size works)
    patch_size: int = 8  # P: side of a square patch in px
    in_chans: int = 3  # input channels (RGB)
    embed_dim: int = 192  # D: token width
    depth: int = 6  # number of transformer blocks
    num_heads: int = 3  # attention heads per block
    mlp_ratio: float = 4.0  # hidden width of the block MLP / embed_dim
    drop_path: float = 0.0  # stochastic depth rate (linearly increasing over blocks)

    def __post_init__(self) -> None:
        check_range("patch_size", self.patch_size, 1, integer=True)
        check_range("img_size", self.img_size, self.patch_size, integer=True)
        if self.img_size % self.patch_size:
            raise ValueError(f"img_size={self.img_size} must be a multiple of patch_size={self.patch_size}")
        check_range("embed_dim", self.embed_dim, 4, integer=True)
        check_range("depth", self.depth, 1, integer=True)
        check_range("num_heads", self.num_heads, 1, integer=True)
        if self.embed_dim % self.num_heads or self.embed_dim % 4:
            raise ValueError(f"embed_dim={self.embed_dim} must be divisible by num_heads={self.num_heads} and by 4")
        check_range("mlp_ratio", self.mlp_ratio, 0, lo_inclusive=False)
        check_range("drop_path", self.drop_path, 0.0, 1.0, hi_inclusive=False)

    @property
    def num_patches(self) -> int:
        return (self.img_size // self.patch_size) ** 2


# Presets: `tiny` is the CPU default (~2.7M params, 64 tokens at 64 px); `vit-b` is the
# paper's SPA-B (86M); `vit-l` the paper's SPA-L.
ENCODER_PRESETS: dict[str, dict[str, Any]] = {
    "tiny": dict(img_size=64, patch_size=8, embed_dim=192, depth=6, num_heads=3),
    "small": dict(img_size=128, patch_size=16, embed_dim=384, depth=12, num_heads=6),
    "vit-b": dict(img_size=224, patch_size=16, embed_dim=768, depth=12, num_heads=12),
    "vit-l": dict(img_size=224, patch_size=16, embed_dim=1024, depth=24, num_heads=16),
}


def encoder_config(preset: str = "tiny", **overrides: Any) -> EncoderConfig:
    """A preset merged with the caller's overrides (the caller wins); unknown keys raise."""
    return from_preset(EncoderConfig, ENCODER_PRESETS, preset, overrides, "encoder config")


# Fields older checkpoints and cards carry that the config no longer has (the mask ratio now lives
# only in the pre-training method's config: SPAConfig / MAEConfig).
LEGACY_ENCODER_KEYS = ("mask_ratio",)


def encoder_config_from_dict(data: dict[str, Any]) -> EncoderConfig:
    """An :class:`EncoderConfig` from a saved dict (checkpoint, config.json, card), legacy keys dropped."""
    return EncoderConfig(**{k: v for k, v in data.items() if k not in LEGACY_ENCODER_KEYS})


class DropPath(nn.Module):
    def __init__(self, p: float) -> None:
        super().__init__()
        self.p = p

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.p == 0.0 or not self.training:
            return x
        keep = torch.rand(x.shape[0], *([1] * (x.ndim - 1)), device=x.device, dtype=x.dtype) >= self.p
        return x * keep / (1.0 - self.p)


class Attention(nn.Module):
    def __init__(self, dim: int, num_heads: int) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.qkv = nn.Linear(dim, dim * 3)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, self.num_heads, d // self.num_heads).permute(2, 0, 3, 1, 4)
        x = F.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2])  # [B, heads, N, d_h]
        return self.proj(x.transpose(1, 2).reshape(b, n, d))


class Block(nn.Module):
    """Pre-norm transformer block (ViT / MAE)."""

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float, drop_path: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, num_heads)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        hidden = int(dim * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim))
        self.drop_path = DropPath(drop_path) if drop_path > 0 else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.drop_path(self.attn(self.norm1(x)))
        return x + self.drop_path(self.mlp(self.norm2(x)))


def random_masking(batch: int, num_tokens: int, mask_ratio: float, device=None,
                   generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """MAE per-sample shuffling. Returns ``ids_keep`` [B, N_keep] and ``mask`` [B, N] (1 = masked).

    Exactly ``round(N * (1 - mask_ratio))`` tokens are kept in every sample (at least one).
    """
    n_keep = max(1, int(round(num_tokens * (1.0 - mask_ratio))))
    noise = torch.rand(batch, num_tokens, device=device, generator=generator)
    ids_shuffle = torch.argsort(noise, dim=1)
    ids_keep = ids_shuffle[:, :n_keep]
    mask = torch.ones(batch, num_tokens, device=device)
    mask.scatter_(1, ids_keep, 0.0)
    return ids_keep, mask


class PatchGrid:
    """``embed_dim``, ``patch_size`` and ``grid_size`` read from ``self.config``: the part of the encoder interface
    every feature source the instruments take shares (this ViT, :class:`spa_lite.model.external.ExternalEncoder`,
    :class:`spa_lite.model.decoded.DecodedState`)."""

    @property
    def embed_dim(self) -> int:
        return self.config.embed_dim

    @property
    def patch_size(self) -> int:
        return self.config.patch_size

    def grid_size(self, h: int, w: int) -> tuple[int, int]:
        p = self.config.patch_size
        if h % p or w % p:
            name = getattr(self.config, "model_name", "")
            where = f" ({getattr(self.config, 'family', '')} {name})" if name else ""
            raise ValueError(f"image size {h}x{w} must be a multiple of patch_size={p}{where}")
        return h // p, w // p


class ViTEncoder(PatchGrid, nn.Module):
    """ViT with MAE masking; masked positions are re-filled with a learnable mask token after
    the encoder (paper Sec. 2.1), so every output has all N patch positions."""

    def __init__(self, config: EncoderConfig) -> None:
        super().__init__()
        self.config = config
        c = config
        self.patch_embed = nn.Conv2d(c.in_chans, c.embed_dim, kernel_size=c.patch_size, stride=c.patch_size)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, c.embed_dim))
        self.mask_token = nn.Parameter(torch.zeros(1, 1, c.embed_dim))
        dpr = [c.drop_path * i / max(c.depth - 1, 1) for i in range(c.depth)]  # linear stochastic depth
        self.blocks = nn.ModuleList(Block(c.embed_dim, c.num_heads, c.mlp_ratio, dpr[i]) for i in range(c.depth))
        self.norm = nn.LayerNorm(c.embed_dim, eps=1e-6)
        self.register_buffer("pixel_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("pixel_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self._pos_cache: dict[tuple[int, int, str], torch.Tensor] = {}
        self._init_weights()

    # -- init (MAE: xavier for linears, patch embed as a linear, small normal for tokens)
    def _init_weights(self) -> None:
        w = self.patch_embed.weight.data
        nn.init.xavier_uniform_(w.view(w.shape[0], -1))
        nn.init.zeros_(self.patch_embed.bias)
        nn.init.normal_(self.cls_token, std=0.02)
        nn.init.normal_(self.mask_token, std=0.02)
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.LayerNorm):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def pos_embed(self, gh: int, gw: int, device) -> torch.Tensor:
        key = (gh, gw, str(device))
        if key not in self._pos_cache:
            self._pos_cache[key] = sincos_2d(self.config.embed_dim, gh, gw, device=device)[None]
        return self._pos_cache[key]  # [1, N, D]

    def normalize(self, images: torch.Tensor) -> torch.Tensor:
        if images.ndim != 4 or images.shape[1] != self.config.in_chans:
            raise ValueError(f"images must be [B, {self.config.in_chans}, H, W] in [0, 1], got {tuple(images.shape)}")
        return (images - self.pixel_mean) / self.pixel_std

    def forward_encoder(self, images: torch.Tensor, mask_ratio: float = 0.0,
                        generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Encode visible patches; re-fill masked positions with the mask token.

        Returns ``cls`` [B, D], ``patch_tokens`` [B, N, D] (all positions, masked ones = mask
        token passed through nothing), ``mask`` [B, N] (1 = masked) and ``grid`` (gh, gw).
        """
        self.grid_size(images.shape[-2], images.shape[-1])  # validates the size
        x = self.patch_embed(self.normalize(images))  # [B, D, gh, gw]
        b, d, gh, gw = x.shape
        x = x.flatten(2).transpose(1, 2) + self.pos_embed(gh, gw, x.device)  # [B, N, D]
        n = x.shape[1]
        if mask_ratio > 0:
            check_range("mask_ratio", mask_ratio, 0.0, 1.0, hi_inclusive=False)
            ids_keep, mask = random_masking(b, n, mask_ratio, device=x.device, generator=generator)
            x = torch.gather(x, 1, ids_keep[..., None].expand(-1, -1, d))  # [B, N_keep, D]
        else:
            ids_keep, mask = None, torch.zeros(b, n, device=x.device)
        x = torch.cat([self.cls_token.expand(b, -1, -1), x], dim=1)
        for blk in self.blocks:
            x = blk(x)
        x = self.norm(x)
        cls, vis = x[:, 0], x[:, 1:]
        if ids_keep is not None:
            full = self.mask_token.to(vis.dtype).expand(b, n, d).clone()
            full.scatter_(1, ids_keep[..., None].expand(-1, -1, d), vis)
            vis = full
        return {"cls": cls, "patch_tokens": vis, "mask": mask, "grid": (gh, gw)}

    def forward_features(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        """Downstream features with masking off: ``cls`` [B, D] and ``patch_tokens`` [B, N, D]."""
        out = self.forward_encoder(images, mask_ratio=0.0)
        return {"cls": out["cls"], "patch_tokens": out["patch_tokens"]}

    def readout_map(self, images: torch.Tensor, mask_ratio: float = 0.0,
                    generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """DPT-style read-out: [CLS] concatenated to every patch token, unpatchified.

        Returns the latent map [B, 2D, H/P, W/P] and the mask [B, N].
        """
        out = self.forward_encoder(images, mask_ratio=mask_ratio, generator=generator)
        tok = out["patch_tokens"]
        b, n, d = tok.shape
        gh, gw = out["grid"]
        tok = torch.cat([tok, out["cls"][:, None].expand(-1, n, -1)], dim=-1)  # [B, N, 2D]
        return tok.transpose(1, 2).reshape(b, 2 * d, gh, gw), out["mask"]

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """The [CLS] feature (the paper's downstream read-out)."""
        return self.forward_features(images)["cls"]


def build_encoder(preset: str = "tiny", seed: int | None = None, **overrides: Any) -> ViTEncoder:
    cfg = encoder_config(preset, **overrides)
    if seed is None:
        return ViTEncoder(cfg)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return ViTEncoder(cfg)


def freeze(module: nn.Module) -> nn.Module:
    module.eval()
    for p in module.parameters():
        p.requires_grad_(False)
    return module


# Checkpoint contract (written by `spa_lite.train`): a dict with
#   "encoder_config": dataclasses.asdict(EncoderConfig), and
#   "encoder_ema" (preferred; the EMA weights downstream uses) or "encoder" state dict.
# A run folder holds it as `checkpoint.pt`.
CHECKPOINT_NAME = "checkpoint.pt"


def random_encoder(body: str, param: str = "encoder") -> ViTEncoder:
    """``random:<preset>[:<seed>]``'s body (``"tiny"``, ``"tiny:3"``; empty = tiny): a frozen, randomly
    initialised ViT (seed 0 unless given)."""
    parts = body.split(":") if body else []
    preset = parts[0] if parts and parts[0] else "tiny"
    if preset not in ENCODER_PRESETS or len(parts) > 2 or (len(parts) == 2 and not parts[1].isdigit()):
        raise ValueError(f"{param}='random:{body}' is not 'random:<preset>[:<seed>]'; allowed presets "
                         f"{sorted(ENCODER_PRESETS)} and a seed that is a non-negative integer")
    seed = int(parts[1]) if len(parts) > 1 else 0
    return freeze(build_encoder(preset, seed=seed))


def load_checkpoint_encoder(path: str | Path, map_location: str = "cpu", param: str = "encoder") -> ViTEncoder:
    """The frozen EMA encoder of an spa-lite run folder or checkpoint file. The file is read with
    ``weights_only=True``: a pickle that would run code is refused. ``param`` names the parameter in
    errors (``encoder``, ``init_from``). Any spec (``random:``, ``zoo:``, ``timm:``, ...) goes through
    :func:`spa_lite.model.registry.load_encoder`."""
    spec = str(path)
    p = Path(spec)
    if p.is_dir():
        p = p / CHECKPOINT_NAME
    if not p.is_file():
        raise ValueError(f"{param} path={spec!r} is neither a run folder with {CHECKPOINT_NAME} nor a checkpoint file")
    from spa_lite.utils.io import safe_torch_load

    ckpt = safe_torch_load(p, param, map_location=map_location)  # never runs code from the file
    if not isinstance(ckpt, dict) or "encoder_config" not in ckpt or not ({"encoder_ema", "encoder"} & set(ckpt)):
        raise ValueError(f"{param} path={spec!r} is not an spa-lite checkpoint (needs 'encoder_config' and "
                         f"'encoder_ema' or 'encoder')")
    key = "encoder_ema" if ckpt.get("encoder_ema") is not None else "encoder"
    state, cfg = ckpt[key], ckpt["encoder_config"]
    if not isinstance(cfg, dict):
        raise ValueError(f"{param} path={spec!r} is not an spa-lite checkpoint: 'encoder_config' is a "
                         f"{type(cfg).__name__}, not a dict of EncoderConfig fields")
    if not isinstance(state, dict) or not state or not all(isinstance(v, torch.Tensor) for v in state.values()):
        what = type(state).__name__ if not isinstance(state, dict) else ("empty" if not state else "not all tensors")
        raise ValueError(f"{param} path={spec!r} is not an spa-lite checkpoint: {key!r} is not a state dict of "
                         f"tensors ({what})")
    try:
        enc = ViTEncoder(encoder_config_from_dict(cfg))
        enc.load_state_dict(state)
    except (TypeError, RuntimeError) as e:
        reason = str(e).strip().splitlines()[0]
        raise ValueError(f"{param} path={spec!r} is not an spa-lite checkpoint: {key!r} does not fit its "
                         f"'encoder_config' ({reason})") from e
    return freeze(enc)


__all__ = ["EncoderConfig", "ENCODER_PRESETS", "encoder_config", "PatchGrid", "ViTEncoder", "build_encoder",
           "load_checkpoint_encoder", "random_encoder", "random_masking", "freeze", "CHECKPOINT_NAME",
           "IMAGENET_MEAN", "IMAGENET_STD"]
