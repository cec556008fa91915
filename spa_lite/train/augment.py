"""Photometric augmentation shared by every pre-training method (Appendix E.2).

The paper applies, with probability 0.5, brightness in [0.875, 1.125], contrast and
saturation in [0.5, 1.5] and hue in [−0.05, 0.05]. The jitter changes ``batch["rgb"]``
only — both what the encoder sees and what the colour / pixel losses compare against, as
the reference pipeline does — and never depth, semantics or cameras. It is drawn per view
from an explicit generator, so a resumed run repeats it exactly.

Not reproduced: the paper's random resized crop (it would need the intrinsics to follow);
the generated data are already at the training size. Hue is rotated in YIQ space, a
standard linear approximation of the HSV hue shift torchvision uses.
"""
from __future__ import annotations

import math
from typing import Any

import torch

BRIGHTNESS = (0.875, 1.125)
CONTRAST = (0.5, 1.5)
SATURATION = (0.5, 1.5)
HUE = (-0.05, 0.05)  # fraction of a full turn

_GRAY = (0.299, 0.587, 0.114)
_RGB2YIQ = ((0.299, 0.587, 0.114), (0.596, -0.274, -0.322), (0.211, -0.523, 0.312))


def _uniform(n: int, lo: float, hi: float, g: torch.Generator) -> torch.Tensor:
    return lo + (hi - lo) * torch.rand(n, generator=g)


def color_jitter(images: torch.Tensor, prob: float, generator: torch.Generator) -> torch.Tensor:
    """Jitter [M, 3, H, W] images in [0, 1]; each image is changed with probability ``prob``."""
    m = images.shape[0]
    g = generator
    # Draw every number whether or not it is used: the stream then depends only on M.
    apply = torch.rand(m, generator=g) < prob
    bright = _uniform(m, *BRIGHTNESS, g)
    contrast = _uniform(m, *CONTRAST, g)
    sat = _uniform(m, *SATURATION, g)
    hue = _uniform(m, *HUE, g)
    dev, dt = images.device, images.dtype
    ones = torch.ones(m)
    bright, contrast, sat = (torch.where(apply, x, ones).to(dev, dt).view(m, 1, 1, 1) for x in (bright, contrast, sat))
    hue = torch.where(apply, hue, torch.zeros(m)).to(dev, dt)
    gray_w = torch.tensor(_GRAY, device=dev, dtype=dt).view(1, 3, 1, 1)

    x = (images * bright).clamp(0, 1)
    gray_mean = (x * gray_w).sum(1, keepdim=True).mean(dim=(2, 3), keepdim=True)  # [M, 1, 1, 1]
    x = (gray_mean + contrast * (x - gray_mean)).clamp(0, 1)
    gray = (x * gray_w).sum(1, keepdim=True)  # [M, 1, H, W]
    x = (gray + sat * (x - gray)).clamp(0, 1)
    # hue: rotate the chroma (I, Q) plane of YIQ by 2π·hue
    a = 2 * math.pi * hue
    cos, sin = torch.cos(a), torch.sin(a)
    rgb2yiq = torch.tensor(_RGB2YIQ, device=dev, dtype=dt)
    yiq2rgb = torch.linalg.inv(rgb2yiq)
    rot = torch.zeros(m, 3, 3, device=dev, dtype=dt)
    rot[:, 0, 0] = 1
    rot[:, 1, 1], rot[:, 1, 2], rot[:, 2, 1], rot[:, 2, 2] = cos, -sin, sin, cos
    mat = yiq2rgb[None] @ rot @ rgb2yiq[None]  # [M, 3, 3]
    x = torch.einsum("mij,mjhw->mihw", mat, x).clamp(0, 1)
    return torch.where(apply.to(dev).view(m, 1, 1, 1), x, images)


def augment_batch(batch: dict[str, Any], kind: str, prob: float, generator: torch.Generator) -> dict[str, Any]:
    """Return a shallow copy of ``batch`` with ``rgb`` [B, V, 3, H, W] augmented per view."""
    if kind == "none":
        return batch
    if kind != "color_jitter":
        raise ValueError(f"augment={kind!r} is not allowed; choose one of ['none', 'color_jitter']")
    rgb = batch["rgb"]
    out = dict(batch)
    out["rgb"] = color_jitter(rgb.flatten(0, 1), prob, generator).reshape(rgb.shape)
    return out


__all__ = ["color_jitter", "augment_batch"]
