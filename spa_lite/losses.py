"""SPA's losses (paper Sec. 2.4 and Appendix A), as plain functions of rendered and target tensors.

L_total = λ_color·L_color + λ_depth·L_depth + λ_semantic·L_semantic
        + λ_eikonal·L_eikonal + λ_sdf·L_sdf + λ_free·L_free,
with the paper's weights 10, 1, 1, 0.01, 10, 1 as defaults.

- L_color: mean over rays of the mean absolute error of the RGB channels (L1; the paper writes
  ‖·‖ without naming the norm; L1 is what Ponder/GO-Surf-style code uses).
- L_depth: mean absolute error of the rendered ray depth on rays with valid depth.
- L_semantic: ``semantic_loss_kind`` "l1" (mean absolute error over channels, default, the same
  norm as colour), "l2" (mean squared error) or "cosine" (1 − cosine similarity: the reference code).
- L_eikonal (Appendix A): mean over samples of (‖∇s(p)‖ − 1)².
- L_sdf, L_free (Appendix A): with b = D − z (ground-truth ray depth minus sample distance),
  ``sdf_band="paper"``: threshold t = 0.05, near-surface |s − b|, free space
  max(0, e^{−α s} − 1, s − b) with α = 5. Which points count as near-surface is
  ``free_space_reading``:
    * "band" (default; iSDF / GO-Surf): near-surface |b| ≤ t; free space only in front of the
      band (b > t); points behind the band (b < −t, unobserved) get no SDF supervision.
    * "literal": Appendix A's inequality as printed: near-surface b ≤ t — so every point behind
      the surface is pulled to s = b = D − z < 0 however deep — and free space b > t.
    * "rest": near-surface |b| ≤ t and free space "the remaining points" on both sides, so the
      e^{−α s} − 1 term also pushes the (correctly negative) SDF behind surfaces up to 0.
  ``free_space_loss`` picks the free-space term: ``"bound"`` is the paper's (above); it is zero for
  any 0 ≤ s ≤ b, so by itself it does not build a distance field in front of surfaces (measured:
  s ≈ 0.03 where the true distance had median 0.53). ``"truncated"`` is GO-Surf's / TSDF
  fusion's target instead: |s − min(b, τ)| with τ = ``free_truncation`` — the ray distance to the
  surface capped at τ (an over-estimate of the true distance for grazing rays, bounded by τ).
  ``sdf_threshold_voxels`` (optional) sets the band half-width t in voxels of the volume (the mean
  voxel edge of each sample in the working frame) instead of the fixed ``sdf_threshold``: the
  paper's t = 0.05 is narrower than one voxel of the tiny 32×32×16 grid (0.045–0.085).
  ``sdf_band="reference"`` (public code): truncation tr = 0.25, near-surface |s − b| for
  |b| ≤ tr, hinge free space relu(tr − s) for b > tr (``free_space_reading`` is ignored).
  Both are averaged over all N_r · N_p samples of rays with valid depth, as Appendix A writes
  (1 / (N_r N_p) Σ), not over the selected points only.
  Lengths (D, z, s, t) are in the renderer's working frame: rescaled by the mean valid depth
  when ``rescale_rays`` is on in :class:`spa_lite.model.spa.SPAConfig` (the reference code's
  choice, so t = 0.05 is 5 % of the mean depth), metres otherwise.
  e^{−α s} is continued linearly beyond α·(−s) = 10 so a badly negative SDF gives a large but
  finite gradient instead of overflowing.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F

from spa_lite.utils.validate import check_choice, check_range

SdfBand = Literal["paper", "reference"]
FreeSpaceReading = Literal["band", "literal", "rest"]
SemanticLossKind = Literal["l1", "l2", "cosine"]
FreeSpaceLoss = Literal["bound", "truncated"]
EXP_CAP = 10.0


@dataclass
class LossConfig:
    """Which losses are on and how they are weighted (paper defaults)."""

    color_loss: bool = True  # render RGB and supervise it
    depth_loss: bool = True  # supervise rendered depth
    semantic_loss: bool = True  # supervise rendered semantic features with the teacher
    lambda_color: float = 10.0  # λ_color (paper 10)
    lambda_depth: float = 1.0  # λ_depth (paper 1)
    lambda_semantic: float = 1.0  # λ_semantic (paper 1)
    lambda_eikonal: float = 0.01  # λ_eikonal (paper 0.01)
    lambda_sdf: float = 10.0  # λ_sdf (paper 10)
    lambda_free: float = 1.0  # λ_free (paper 1)
    sdf_band: SdfBand = "paper"  # "paper" (t = 0.05, α = 5) or "reference" (0.25 truncation, hinge)
    free_space_reading: FreeSpaceReading = "band"  # which samples are near-surface vs free (see module doc)
    sdf_threshold: float = 0.05  # t: near-surface threshold (paper 0.05), working-frame units
    sdf_truncation: float = 0.25  # tr for sdf_band="reference" (reference code 0.25)
    free_alpha: float = 5.0  # α of the free-space term (paper 5)
    free_space_loss: FreeSpaceLoss = "bound"  # "bound" (paper: max(0, e^-αs - 1, s - b)) or "truncated" (|s - min(b, τ)|)
    free_truncation: float = 0.25  # τ of free_space_loss="truncated", working-frame units
    sdf_threshold_voxels: float | None = None  # band half-width t in voxels (overrides sdf_threshold); None = off
    semantic_loss_kind: SemanticLossKind = "l1"  # "l1", "l2" (MSE) or "cosine" (reference)

    def __post_init__(self) -> None:
        for name in ("lambda_color", "lambda_depth", "lambda_semantic", "lambda_eikonal", "lambda_sdf",
                     "lambda_free", "free_alpha"):
            check_range(name, getattr(self, name), 0.0)
        check_range("sdf_threshold", self.sdf_threshold, 0.0, lo_inclusive=False)
        check_range("sdf_truncation", self.sdf_truncation, 0.0, lo_inclusive=False)
        check_choice("sdf_band", self.sdf_band, ["paper", "reference"])
        check_choice("free_space_reading", self.free_space_reading, ["band", "literal", "rest"])
        check_choice("semantic_loss_kind", self.semantic_loss_kind, ["l1", "l2", "cosine"])
        check_choice("free_space_loss", self.free_space_loss, ["bound", "truncated"])
        check_range("free_truncation", self.free_truncation, 0.0, lo_inclusive=False)
        if self.sdf_threshold_voxels is not None:
            check_range("sdf_threshold_voxels", self.sdf_threshold_voxels, 0.0, lo_inclusive=False)
        for name in ("color_loss", "depth_loss", "semantic_loss"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}={getattr(self, name)!r} must be a bool")
        if not (self.color_loss or self.depth_loss or self.semantic_loss):
            raise ValueError("color_loss, depth_loss and semantic_loss are all False; at least one rendering "
                             "loss must be on")


def _masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``x`` [B, R] over ``mask`` [B, R] (0 when the mask is empty, keeping the graph)."""
    m = mask.to(x.dtype)
    return (x * m).sum() / m.sum().clamp(min=1.0)


def color_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """L1 colour error: ``pred``/``target`` [B, R, 3], ``mask`` [B, R]."""
    return _masked_mean((pred - target).abs().mean(-1), mask)


def depth_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """L1 ray-depth error on rays with valid depth: [B, R]."""
    return _masked_mean((pred - target).abs(), mask)


def semantic_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                  kind: SemanticLossKind = "l1") -> torch.Tensor:
    """Feature error per ray: ``pred``/``target`` [B, R, C]."""
    check_choice("semantic_loss_kind", kind, ["l1", "l2", "cosine"])
    if kind == "l1":
        err = (pred - target).abs().mean(-1)
    elif kind == "l2":
        err = (pred - target).pow(2).mean(-1)
    else:
        err = 1.0 - F.cosine_similarity(pred, target, dim=-1, eps=1e-8)
    return _masked_mean(err, mask)


def eikonal_loss(sdf_grad: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Appendix A: mean (‖∇s‖ − 1)² over the samples [B, R, S, 3] of rays in ``mask`` [B, R]."""
    err = (sdf_grad.norm(dim=-1) - 1.0).pow(2).mean(-1)  # [B, R]
    return _masked_mean(err, mask)


def _exp_neg(x: torch.Tensor, alpha: float) -> torch.Tensor:
    """e^{−α x}, continued linearly (same value and slope) beyond −α x = EXP_CAP."""
    a = -alpha * x
    cap = torch.as_tensor(EXP_CAP, dtype=x.dtype, device=x.device)
    return torch.where(a <= cap, torch.exp(a.clamp(max=EXP_CAP)), torch.exp(cap) * (1.0 + a - cap))


def sdf_masks(b: torch.Tensor, cfg: LossConfig, threshold: torch.Tensor | float | None = None
              ) -> tuple[torch.Tensor, torch.Tensor]:
    """Near-surface and free-space masks of samples with b = D − z, per ``cfg`` (see module doc).

    ``threshold`` (a number or a tensor broadcastable to ``b``) replaces ``cfg.sdf_threshold``.
    """
    if cfg.sdf_band == "reference":
        tr = cfg.sdf_truncation
        return b.abs() <= tr, b > tr
    t = cfg.sdf_threshold if threshold is None else threshold
    if cfg.free_space_reading == "band":
        return b.abs() <= t, b > t
    if cfg.free_space_reading == "literal":
        return b <= t, b > t
    near = b.abs() <= t
    return near, ~near


def band_threshold(cfg: LossConfig, voxel: torch.Tensor | None) -> torch.Tensor | float:
    """The band half-width t: ``sdf_threshold``, or ``sdf_threshold_voxels`` × ``voxel`` [B] → [B, 1, 1]."""
    if cfg.sdf_threshold_voxels is None:
        return cfg.sdf_threshold
    if voxel is None:
        raise ValueError("sdf_threshold_voxels is set but the target has no 'voxel' size (working frame) per sample")
    return (cfg.sdf_threshold_voxels * voxel).reshape(-1, 1, 1)


def sdf_losses(t: torch.Tensor, sdf: torch.Tensor, depth: torch.Tensor, valid: torch.Tensor,
               cfg: LossConfig, voxel: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(L_sdf, L_free) from sample distances ``t`` and SDF values ``sdf`` [B, R, S], ground-truth ray
    depth ``depth`` [B, R] and ``valid`` [B, R]; averaged over all samples of valid rays.
    ``voxel`` [B]: the mean voxel edge (working frame), needed by ``sdf_threshold_voxels``."""
    b = depth[..., None] - t  # [B, R, S] approximate SDF
    near, free = sdf_masks(b, cfg, band_threshold(cfg, voxel))
    l_near = (sdf - b).abs() * near
    if cfg.sdf_band == "reference":
        l_free = F.relu(cfg.sdf_truncation - sdf) * free
    elif cfg.free_space_loss == "truncated":
        l_free = (sdf - b.clamp(max=cfg.free_truncation)).abs() * free
    else:
        zero = torch.zeros_like(sdf)
        l_free = torch.maximum(torch.maximum(zero, _exp_neg(sdf, cfg.free_alpha) - 1.0), sdf - b) * free
    return _masked_mean(l_near.mean(-1), valid), _masked_mean(l_free.mean(-1), valid)


def spa_losses(render: dict[str, torch.Tensor], target: dict[str, torch.Tensor], cfg: LossConfig
               ) -> dict[str, torch.Tensor]:
    """All terms. ``render``: ``rgb`` [B,R,3], ``depth`` [B,R], ``semantic`` [B,R,C] or None, ``t``,
    ``sdf`` [B,R,S], ``sdf_grad`` [B,R,S,3]. ``target``: ``rgb``, ``depth``, ``semantic`` (or None),
    ``valid`` (valid depth and hits the box) and ``hit`` masks [B, R], and optionally ``voxel`` [B]
    (mean voxel edge, working frame; needed by ``sdf_threshold_voxels``).

    Returns ``loss`` (weighted total) and the unweighted terms ``loss/<name>``; switched-off
    rendering losses are absent.
    """
    hit, valid = target["hit"], target["valid"]
    out: dict[str, torch.Tensor] = {}
    total = render["sdf"].new_zeros(())
    if cfg.color_loss:
        out["loss/color"] = color_loss(render["rgb"], target["rgb"], hit)
        total = total + cfg.lambda_color * out["loss/color"]
    if cfg.depth_loss:
        out["loss/depth"] = depth_loss(render["depth"], target["depth"], valid)
        total = total + cfg.lambda_depth * out["loss/depth"]
    if cfg.semantic_loss:
        out["loss/semantic"] = semantic_loss(render["semantic"], target["semantic"], hit, cfg.semantic_loss_kind)
        total = total + cfg.lambda_semantic * out["loss/semantic"]
    if render.get("sdf_grad") is not None:
        out["loss/eikonal"] = eikonal_loss(render["sdf_grad"], hit)
        total = total + cfg.lambda_eikonal * out["loss/eikonal"]
    out["loss/sdf"], out["loss/free"] = sdf_losses(render["t"], render["sdf"], target["depth"], valid, cfg,
                                                   target.get("voxel"))
    total = total + cfg.lambda_sdf * out["loss/sdf"] + cfg.lambda_free * out["loss/free"]
    out["loss"] = total
    return out


__all__ = ["LossConfig", "color_loss", "depth_loss", "semantic_loss", "eikonal_loss", "sdf_losses", "sdf_masks",
           "spa_losses", "band_threshold", "SdfBand", "FreeSpaceReading", "SemanticLossKind", "FreeSpaceLoss"]
