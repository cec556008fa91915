"""Positive-control encoders: the kit's ViT trained on ground-truth 3D labels (issue 26).

These are **instrument calibrators, not competitors**: they see labels the paper's methods never
see (the renderer's depth, the cameras' poses), so an instrument that cannot tell them from random
init is blind at its budget. Same encoder, data, batch, steps and optimiser as the SPA / MAE
releases; only the objective differs. No masking: every patch is seen.

Targets (:class:`SupConfig`):

- ``depth`` — **sup-depth**: a DPT-style head on the patch tokens (3×3 convs on the token grid,
  then a per-patch pixel-shuffle to full resolution) regresses log z-depth with the scale-invariant
  log loss of Eigen et al. (λ = 0.5) and camera-frame surface normals (1 − cos), from single views.
- ``xyz`` — **sup-xyz**: the same head regresses every pixel's 3D point in the scene's frame (the
  NOCS idea; smooth-L1 in metres), and the [CLS] token regresses the camera's pose in the scene
  frame (rotation matrix and centre, MSE). From two such maps the relative pose follows, so this
  is the pose probe's upper bound — for the patch readouts through the maps, for [CLS] directly.
- ``state`` — **sup-state**: the [CLS] token regresses the simulator's standardised low-dimensional
  state behind each frame of a suite's demonstrations (MSE; :mod:`spa_lite.embodied.state_frames`):
  the upper bound of a frozen visual encoder under behaviour cloning, which reads [CLS].

Only the encoder is released; the heads are training scaffolding.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import torch
import torch.nn as nn
import torch.nn.functional as F

from spa_lite.data.surface import normals_from_depth, world_points
from spa_lite.model.encoder import ViTEncoder
from spa_lite.utils.validate import check_choice, check_range

TARGETS = ("depth", "xyz", "state")


@dataclass
class SupConfig:
    """The supervised positive control's target and head."""

    target: Literal["depth", "xyz", "state"] = "depth"  # depth (+ normals), scene xyz (+ [CLS] pose) or [CLS] state
    head_hidden: int = 128  # channels of the dense head's two 3×3 convs
    si_lambda: float = 0.5  # scale-invariant log loss weight of the squared mean (Eigen et al. 2014: 0.5)
    normal_weight: float = 1.0  # weight of the normal loss (target depth)
    pose_weight: float = 1.0  # weight of the [CLS] camera-pose loss (target xyz)
    state_dim: int = 39  # width of the state regressed by target state (Meta-World's observation)

    def __post_init__(self) -> None:
        check_choice("target", self.target, TARGETS)
        check_range("head_hidden", self.head_hidden, 1, integer=True)
        check_range("si_lambda", self.si_lambda, 0.0, 1.0)
        check_range("normal_weight", self.normal_weight, 0.0)
        check_range("pose_weight", self.pose_weight, 0.0)
        check_range("state_dim", self.state_dim, 1, integer=True)


class DenseHead(nn.Module):
    """Patch tokens [B, N, D] on a gh × gw grid → per-pixel maps [B, C, gh·P, gw·P]."""

    def __init__(self, dim: int, hidden: int, out_channels: int, patch: int) -> None:
        super().__init__()
        self.patch, self.out_channels = patch, out_channels
        self.net = nn.Sequential(nn.Conv2d(dim, hidden, 3, padding=1), nn.GELU(),
                                 nn.Conv2d(hidden, hidden, 3, padding=1), nn.GELU(),
                                 nn.Conv2d(hidden, out_channels * patch * patch, 1))

    def forward(self, tokens: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
        b, n, d = tokens.shape
        x = tokens.transpose(1, 2).reshape(b, d, *grid)
        return F.pixel_shuffle(self.net(x), self.patch)


def si_log_loss(pred_log: torch.Tensor, depth: torch.Tensor, lam: float = 0.5) -> torch.Tensor:
    """Scale-invariant log loss per image, averaged: mean(g²) − λ·mean(g)², g = pred − log depth on
    valid pixels (depth > 0). ``pred_log`` and ``depth`` [B, H, W]. Zero for λ = 1 whenever the
    prediction is the truth times any constant; zero for every λ when it is the truth."""
    valid = depth > 0
    g = torch.where(valid, pred_log - torch.log(depth.clamp_min(1e-6)), torch.zeros_like(pred_log))
    n = valid.flatten(1).sum(1).clamp_min(1)
    m1 = g.flatten(1).sum(1) / n
    m2 = (g ** 2).flatten(1).sum(1) / n
    keep = valid.flatten(1).any(1)
    per = m2 - lam * m1 ** 2
    return per[keep].mean() if keep.any() else pred_log.sum() * 0.0


def pose_target(cam2world: torch.Tensor) -> torch.Tensor:
    """[..., 4, 4] → [..., 12]: the camera's rotation (row-major) and centre in the scene frame."""
    return torch.cat([cam2world[..., :3, :3].flatten(-2), cam2world[..., :3, 3]], dim=-1)


class SupModel(nn.Module):
    """Encoder + dense head (+ a [CLS] pose head for ``xyz``); ``forward(batch)`` returns the loss."""

    ddp_find_unused_parameters = False

    def __init__(self, encoder: ViTEncoder, cfg: SupConfig | None = None) -> None:
        super().__init__()
        self.encoder = encoder
        self.cfg = cfg = cfg or SupConfig()
        d, p = encoder.embed_dim, encoder.patch_size
        self.head = DenseHead(d, cfg.head_hidden, 4 if cfg.target == "depth" else 3, p) if cfg.target != "state" else None
        self.pose_head = nn.Linear(d, 12) if cfg.target == "xyz" else None
        self.state_head = nn.Linear(d, cfg.state_dim) if cfg.target == "state" else None

    def forward(self, batch: dict[str, Any], generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        rgb = batch["rgb"]
        if rgb.ndim != 5:
            raise ValueError(f"batch['rgb'] must be [B, V, 3, H, W], got {tuple(rgb.shape)}")
        images = rgb.flatten(0, 1)  # [B·V, 3, H, W]
        if self.cfg.target == "state":
            enc = self.encoder.forward_encoder(images, mask_ratio=0.0)
            state = batch["state"].flatten(0, 1).float()  # [B·V, S], standardised
            if state.shape[-1] != self.cfg.state_dim:
                raise ValueError(f"batch['state'] has {state.shape[-1]} dims; state_dim={self.cfg.state_dim}")
            loss = F.mse_loss(self.state_head(enc["cls"]).float(), state)
            return {"loss": loss, "loss/state": loss.detach()}
        depth = batch["depth"].flatten(0, 1).float()  # [B·V, H, W]
        K = batch["K"].flatten(0, 1).float()
        c2w = batch["cam2world"].flatten(0, 1).float()
        enc = self.encoder.forward_encoder(images, mask_ratio=0.0)
        out = self.head(enc["patch_tokens"], enc["grid"]).float()  # [B·V, C, H, W]
        if out.shape[-2:] != depth.shape[-2:]:
            raise ValueError(f"depth maps {tuple(depth.shape[-2:])} do not match the images {tuple(out.shape[-2:])}")
        valid = depth > 0
        terms: dict[str, torch.Tensor] = {}
        if self.cfg.target == "depth":
            terms["loss/si_log"] = si_log_loss(out[:, 0], depth, self.cfg.si_lambda)
            n_true, n_ok = normals_from_depth(depth, K)
            n_pred = F.normalize(out[:, 1:4].movedim(1, -1), dim=-1)
            cos = (n_pred * n_true).sum(-1)
            terms["loss/normal"] = ((1 - cos) * n_ok).sum() / n_ok.sum().clamp_min(1)
            loss = terms["loss/si_log"] + self.cfg.normal_weight * terms["loss/normal"]
            with torch.no_grad():
                pd = torch.exp(out[:, 0])
                terms["metric/abs_rel"] = ((pd - depth).abs() / depth.clamp_min(1e-6) * valid).sum() / valid.sum().clamp_min(1)
        else:
            xyz = world_points(depth, K, c2w)  # [B·V, H, W, 3]
            err = F.smooth_l1_loss(out.movedim(1, -1), xyz, reduction="none", beta=0.1).mean(-1)
            terms["loss/xyz"] = (err * valid).sum() / valid.sum().clamp_min(1)
            terms["loss/pose"] = F.mse_loss(self.pose_head(enc["cls"]).float(), pose_target(c2w))
            loss = terms["loss/xyz"] + self.cfg.pose_weight * terms["loss/pose"]
        return {"loss": loss, **{k: v.detach() for k, v in terms.items()}}


__all__ = ["SupConfig", "SupModel", "DenseHead", "si_log_loss", "pose_target", "TARGETS"]
