"""Feature upsampler: latent read-out map [B, 2D, H/P, W/P] → feature map [B, C, H, W] (paper Sec. 2.1).

Two layers, each conv → GELU → pixel shuffle. The paper's upscale factor is √P per layer; for a
patch size that is not a perfect square the two factors are the most balanced pair whose
product is P (P = 8 → (4, 2)).

The read-out concatenates [CLS] to every patch token, so half of the first convolution's input
is one vector per image. conv(concat(patch, cls)) = conv_patch(patch) + conv_cls(cls), and
conv_cls of a constant map is, at each pixel, the sum of the per-tap products W_k · cls over the
taps that fall inside the image (the zero padding drops the others at the borders): a [taps]
× [pixels] mask times one small product per image instead of a convolution. :meth:`forward`
detects a constant second half and takes that path (its input gradient stays exact, so the
backward saves the cls weight gradient but not the cls input gradient); :meth:`forward_split`
takes patch map and [CLS] apart and saves both. Equal to the plain convolution within float
rounding (tests/test_kernels.py).
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from spa_lite.utils.validate import check_range


def upsample_factors(patch_size: int) -> tuple[int, int]:
    """Two integer factors whose product is ``patch_size``: (√P, √P) when P is a square, else the
    most balanced pair, larger first."""
    check_range("patch_size", patch_size, 1, integer=True)
    a = math.isqrt(patch_size)
    while patch_size % a:
        a -= 1
    return patch_size // a, a


def tap_mask(h: int, w: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """[9, h·w]: 1 where tap (ky, kx) of a 3×3, padding-1 convolution at pixel (i, j) reads inside
    the image, i.e. 0 ≤ i + ky − 1 < h and 0 ≤ j + kx − 1 < w."""
    i = torch.arange(h, device=device)[None, :, None]
    j = torch.arange(w, device=device)[None, None, :]
    k = torch.arange(3, device=device)
    ky, kx = k.repeat_interleave(3)[:, None, None], k.repeat(3)[:, None, None]
    ok = (i + ky - 1 >= 0) & (i + ky - 1 < h) & (j + kx - 1 >= 0) & (j + kx - 1 < w)
    return ok.reshape(9, h * w).to(dtype)


def constant_conv(cls: torch.Tensor, weight: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """3×3, padding-1 ``conv2d`` of the constant maps ``cls`` [B, Ci] (no bias) → [B, O, h, w]."""
    per_tap = torch.einsum("oik,bi->bok", weight.flatten(2), cls)  # [B, O, 9]
    return (per_tap @ tap_mask(h, w, cls.device, cls.dtype)).reshape(cls.shape[0], -1, h, w)


class _ConstantHalfConv(torch.autograd.Function):
    """conv2d(x, weight, bias, padding=1) for x whose channels ``split:`` are constant per image."""

    @staticmethod
    def forward(ctx, x, weight, bias, split: int):
        h, w = x.shape[-2:]
        xp, xc = x[:, :split].contiguous(), x[:, split:].contiguous()
        wp, wc = weight[:, :split].contiguous(), weight[:, split:].contiguous()  # split once, used thrice
        out = F.conv2d(xp, wp, bias, padding=1) + constant_conv(xc[:, :, 0, 0], wc, h, w)
        ctx.save_for_backward(xp, xc, wp, wc)
        ctx.has_bias = bias is not None
        return out

    @staticmethod
    def backward(ctx, g):
        xp, xc, wp, wc = ctx.saved_tensors
        h, w = xp.shape[-2:]
        g = g.contiguous()
        conv = dict(bias_sizes=None, stride=[1, 1], padding=[1, 1], dilation=[1, 1], transposed=False,
                    output_padding=[0, 0], groups=1)
        gxp, gwp, _ = torch.ops.aten.convolution_backward(g, xp, wp, output_mask=[True, True, False], **conv)
        # exact input gradient of the constant half (a full transposed convolution) ...
        gxc, _, _ = torch.ops.aten.convolution_backward(g, xc, wc, output_mask=[True, False, False], **conv)
        # ... but its weight gradient only needs the gradient summed over each tap's valid pixels
        per_tap = g.flatten(2) @ tap_mask(h, w, g.device, g.dtype).t()  # [B, O, 9]
        gwc = torch.einsum("bok,bi->oik", per_tap, xc[:, :, 0, 0]).reshape(wc.shape)
        gb = g.sum((0, 2, 3)) if ctx.has_bias else None
        return torch.cat([gxp, gxc], 1), torch.cat([gwp, gwc], 1), gb, None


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

    def _rest(self, y: torch.Tensor) -> torch.Tensor:
        return self.layer2(self.layer1[2](self.layer1[1](y))).contiguous()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """[B, 2D, h, w] → [B, out_dim, h·P, w·P] (contiguous)."""
        conv = self.layer1[0]
        half = x.shape[1] // 2
        if x.shape[1] % 2 == 0 and x.shape[-2] * x.shape[-1] > 1 and self._constant(x[:, half:]):
            return self._rest(_ConstantHalfConv.apply(x, conv.weight, conv.bias, half))
        return self.layer2(self.layer1(x)).contiguous()

    def forward_split(self, patch_map: torch.Tensor, cls: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` of ``concat(patch_map [B, D, h, w], cls [B, D'] broadcast)`` without
        forming the concatenation: the [CLS] half costs one small product per image."""
        conv = self.layer1[0]
        d = patch_map.shape[1]
        if d + cls.shape[1] != conv.in_channels:
            raise ValueError(f"patch_map channels {d} + cls channels {cls.shape[1]} != in_dim={conv.in_channels}")
        h, w = patch_map.shape[-2:]
        y = F.conv2d(patch_map, conv.weight[:, :d], conv.bias, padding=1) + constant_conv(cls, conv.weight[:, d:], h, w)
        return self._rest(y)

    @staticmethod
    def _constant(x: torch.Tensor) -> bool:
        with torch.no_grad():
            return bool(torch.equal(x, x[:, :, :1, :1].expand_as(x)))


__all__ = ["FeatureUpsampler", "upsample_factors", "tap_mask", "constant_conv"]
