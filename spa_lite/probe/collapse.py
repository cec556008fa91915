"""A feature-collapse diagnostic per encoder (issue 32): effective rank and across-image variance.

From the frozen features of a fixed image set:

- **RankMe** (Garrido et al., ICML 2023): the exponential of the entropy of the normalised singular
  values of the feature matrix, ``exp(−Σ p_k log p_k)`` with ``p_k = σ_k / Σσ + ε`` (ε = 1e-7, the
  paper's). It lies in [1, min(N, D)]: 1 when every feature is the same direction, D when the
  singular values are equal. Of [CLS] ([N, D]) and of the patch tokens ([N·T, D], every token a row).
- **Across-image variance share**: the variance across images, summed over dimensions (and, for
  patch tokens, over positions: the variance of each position's token across images), over the mean
  squared norm. 1 for zero-mean features; near 0 for a near-constant feature with a small varying
  part — what a probe sees as "nothing changes between images", and a known sign of collapse.
- ``sd_median``: the median over dimensions (and positions) of the across-image standard deviation,
  the number issue 32 measured first.

The numbers describe the features' geometry, not their content: a high rank can be noise (random
init has a high rank), so they are read beside the probes, never instead of them.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

RANKME_EPS = 1e-7
DEFAULT_IMAGES = 64  # images of the fixed set


def rankme(z: torch.Tensor, eps: float = RANKME_EPS) -> float:
    """RankMe of a feature matrix [N, D] (not centred, as in the paper)."""
    if z.ndim != 2 or z.shape[0] < 1:
        raise ValueError(f"features must be [N, D] with N >= 1, got {tuple(z.shape)}")
    s = torch.linalg.svdvals(z.double())
    if float(s.sum()) == 0.0:
        return 1.0
    p = s / s.sum() + eps
    return float(torch.exp(-(p * torch.log(p)).sum()))


def variance_share(z: torch.Tensor) -> float:
    """Across-image variance over the mean squared norm of features [N, ...] (N images first)."""
    x = z.double().flatten(1)
    second = float((x ** 2).sum(1).mean())
    if second == 0.0:
        return 0.0
    return float(x.var(0, unbiased=False).sum()) / second


def sd_median(z: torch.Tensor) -> float:
    """Median over the remaining dimensions of the across-image standard deviation of [N, ...]."""
    return float(z.double().flatten(1).std(0, unbiased=False).median())


def describe(z: torch.Tensor, tokens: bool = False) -> dict:
    """RankMe, variance share and sd median of [CLS] features [N, D] or patch tokens [N, T, D]."""
    rows = z.reshape(-1, z.shape[-1]) if tokens else z
    return {"rankme": rankme(rows), "rankme_max": int(min(rows.shape)), "variance_share": variance_share(z),
            "sd_median": sd_median(z)}


@torch.no_grad()
def encoder_collapse(encoder: nn.Module, images: torch.Tensor, batch_size: int = 32,
                     image_size: int | None = None) -> dict:
    """The diagnostic of ``encoder.forward_features`` on images [N, 3, H, W] in [0, 1]:
    ``{"cls": {...}, "patch": {...}, "images": N}``. The encoder runs in eval mode (restored after)."""
    if images.ndim != 4 or images.shape[0] < 2:
        raise ValueError(f"images must be [N >= 2, 3, H, W], got {tuple(images.shape)}")
    was = encoder.training
    encoder.eval()
    device = next(encoder.parameters()).device
    cls, patch = [], []
    try:
        for i in range(0, images.shape[0], batch_size):
            img = images[i:i + batch_size].to(device).float()
            if image_size is not None and img.shape[-1] != image_size:
                img = F.interpolate(img, size=(image_size, image_size), mode="bilinear", align_corners=False)
            out = encoder.forward_features(img)
            cls.append(out["cls"].float().cpu())
            patch.append(out["patch_tokens"].float().cpu())
    finally:
        encoder.train(was)
    return {"cls": describe(torch.cat(cls)), "patch": describe(torch.cat(patch), tokens=True),
            "images": int(images.shape[0])}


def dataset_images(dataset, n: int = DEFAULT_IMAGES) -> torch.Tensor:
    """The fixed image set of a multi-view dataset: its samples' views in order, the first ``n``."""
    out, count = [], 0
    for i in range(len(dataset)):
        rgb = dataset[i]["rgb"]  # [V, 3, H, W]
        out.append(rgb[: n - count])
        count += out[-1].shape[0]
        if count >= n:
            break
    if count < 2:
        raise ValueError(f"the dataset holds {count} image(s); the diagnostic needs at least 2")
    return torch.cat(out)


__all__ = ["rankme", "variance_share", "sd_median", "describe", "encoder_collapse", "dataset_images",
           "RANKME_EPS", "DEFAULT_IMAGES"]
