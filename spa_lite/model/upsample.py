"""Feature upsampler: latent read-out map [B, 2D, H/P, W/P] → feature map [B, C, H, W] (paper Sec. 2.1).

Two layers, each conv → GELU → pixel shuffle. The paper's upscale factor is √P per layer; for a
patch size that is not a perfect square the two factors are the most balanced pair whose
product is P (P = 8 → (4, 2)).
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn

from spa_lite.utils.validate import check_range


def upsample_factors(patch_size: int) -> tuple[int, int]:
    """Two integer factors whose product is ``patch_size``: (√P, √P) when P is a square, else the
    most balanced pair, larger first."""
    check_range("patch_size", patch_size, 1, integer=True)
    a = math.isqrt(patch_size)
    while patch_size % a:
        a -= 1
    return patch_size // a, a


class FeatureUpsampler(nn.Module):
    """conv3x3 → GELU → PixelShuffle(f1), conv3x3 → GELU → PixelShuffle(f2)."""

    def __init__(self, in_dim: int, out_dim: int, patch_size: int, hidden_dim: int | None = None,
                 factors: tuple[int, int] | None = None) -> None:
        super().__init__()
        check_range("in_dim", in_dim, 1, integer=True)
        check_range("out_dim", out_dim, 1, integer=True)
        f1, f2 = upsample_factors(patch_size) if factors is None else tuple(factors)
        if f1 * f2 != patch_size:
            raise ValueError(f"upsample factors={factors} must multiply to patch_size={patch_size}")
        hidden = hidden_dim or out_dim
        check_range("hidden_dim", hidden, 1, integer=True)
        self.factors = (f1, f2)
        self.layer1 = nn.Sequential(nn.Conv2d(in_dim, hidden * f1 * f1, 3, padding=1), nn.GELU(), nn.PixelShuffle(f1))
        self.layer2 = nn.Sequential(nn.Conv2d(hidden, out_dim * f2 * f2, 3, padding=1), nn.GELU(), nn.PixelShuffle(f2))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """[B, 2D, h, w] → [B, out_dim, h·P, w·P] (contiguous)."""
        return self.layer2(self.layer1(x)).contiguous()


__all__ = ["FeatureUpsampler", "upsample_factors"]
