"""Rays from pixels (paper Sec. 2.3: p_j = o + t_j d).

Conventions:
- Pixel (row i, column j) has its centre at ``(u, v) = (j + 0.5, i + 0.5)`` (as in
  ``spa_lite.data.cameras``); the camera ray through it is ``K^-1 (u, v, 1)`` in OpenCV camera
  axes, rotated into the world with ``cam2world``.
- ``directions`` are unit vectors, so ``t`` is the Euclidean distance along the ray. Depth maps
  hold z-depth; ``z_to_ray`` = ‖K^-1 (u, v, 1)‖ converts z-depth to ray distance (ray = z · z_to_ray).
- A batch of rays keeps views flattened: ``[B, R]`` with ``R = V * rays_per_view`` and
  ``view_index`` [B, R] saying which view each ray comes from.
- ``nears``/``fars`` come from the ray–box intersection (slab test) with the scene box, and
  ``nears >= near_min`` (0.1 by default, in the working frame's units).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch

from spa_lite.utils.validate import check_range


@dataclass
class Rays:
    """A flat bundle of rays per sample; every field is [B, R, ...]."""

    origins: torch.Tensor  # [B, R, 3] camera centres in the working frame
    directions: torch.Tensor  # [B, R, 3] unit directions in the world
    nears: torch.Tensor  # [B, R] entry distance into the scene box (>= near_min)
    fars: torch.Tensor  # [B, R] exit distance from the scene box
    hit: torch.Tensor  # [B, R] bool: the ray crosses the box (fars > nears)
    depth: torch.Tensor  # [B, R] ground-truth ray distance in the working frame, 0 = invalid
    valid: torch.Tensor  # [B, R] bool: valid depth and the ray hits the box
    z_to_ray: torch.Tensor  # [B, R] ray distance per unit of z-depth
    view_index: torch.Tensor  # [B, R] int64 index of the source view
    pixels: torch.Tensor  # [B, R, 2] int64 (row, column) of the source pixel

    def slice(self, start: int, stop: int) -> "Rays":
        return Rays(**{f.name: getattr(self, f.name)[:, start:stop] for f in dataclasses.fields(self)})

    @property
    def num_rays(self) -> int:
        return self.origins.shape[1]


def sample_pixels(depth: torch.Tensor, n_rays: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """``n_rays`` distinct pixels per view, drawn uniformly among pixels with valid depth (> 0).

    ``depth`` [B, V, H, W] → flat pixel indices [B, V, n_rays]. Views with fewer valid pixels
    than ``n_rays`` are topped up with invalid ones (masked out of the losses later).
    """
    b, v, h, w = depth.shape
    check_range("rays_per_view", n_rays, 1, h * w, integer=True)
    score = torch.rand(b, v, h * w, device=depth.device, generator=generator)
    score = score + (depth.reshape(b, v, h * w) > 0).to(score.dtype)  # valid pixels rank first
    return torch.topk(score, n_rays, dim=-1).indices  # [B, V, n_rays]


def ray_box(origins: torch.Tensor, directions: torch.Tensor, bounds: torch.Tensor, near_min: float
            ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Slab test against the box ``bounds`` [B, 2, 3] → nears, fars [B, R] and hit [B, R]."""
    d = torch.where(directions.abs() < 1e-9, torch.full_like(directions, 1e-9), directions)
    t0 = (bounds[:, None, 0] - origins) / d  # [B, R, 3]
    t1 = (bounds[:, None, 1] - origins) / d
    t_in = torch.minimum(t0, t1).amax(-1)
    t_out = torch.maximum(t0, t1).amin(-1)
    nears = t_in.clamp(min=near_min)
    hit = t_out > nears
    fars = torch.where(hit, t_out, nears + 1e-3)
    return nears, fars, hit


def rays_from_pixels(pixel_index: torch.Tensor, width: int, K: torch.Tensor, cam2world: torch.Tensor,
                     depth: torch.Tensor, bounds: torch.Tensor, scale: torch.Tensor | None = None,
                     near_min: float = 0.1) -> Rays:
    """Rays through flat ``pixel_index`` [B, V, R] of views with ``K`` [B, V, 3, 3], ``cam2world``
    [B, V, 4, 4] and z-depth maps ``depth`` [B, V, H, W] (metres).

    ``bounds`` [B, 2, 3] is the scene box in metres. ``scale`` [B] (optional) divides every
    length — origins, box, depth — to work in a rescaled frame (the reference code rescales rays
    by the mean valid depth); ``near_min`` is in the working frame's units.
    """
    b, v, r = pixel_index.shape
    dev, dt = K.device, K.dtype
    rows, cols = pixel_index // width, pixel_index % width
    uv1 = torch.stack([cols.to(dt) + 0.5, rows.to(dt) + 0.5, torch.ones_like(rows, dtype=dt)], -1)  # [B, V, R, 3]
    d_cam = uv1 @ torch.linalg.inv(K).transpose(-1, -2)  # [B, V, R, 3], z component 1
    z_to_ray = d_cam.norm(dim=-1)
    d_world = d_cam @ cam2world[..., :3, :3].transpose(-1, -2) / z_to_ray[..., None]
    origins = cam2world[..., None, :3, 3].expand(b, v, r, 3)
    z = torch.gather(depth.reshape(b, v, -1), 2, pixel_index)  # [B, V, R]
    ray_depth = z * z_to_ray
    s = torch.ones(b, device=dev, dtype=dt) if scale is None else scale.to(dt)
    flat = lambda x: x.reshape(b, v * r, *x.shape[3:])  # noqa: E731
    origins = flat(origins) / s[:, None, None]
    box = bounds / s[:, None, None]
    directions = flat(d_world)
    nears, fars, hit = ray_box(origins, directions, box, near_min)
    ray_depth = flat(ray_depth) / s[:, None]
    view_index = torch.arange(v, device=dev).view(1, v, 1).expand(b, v, r)
    return Rays(origins=origins, directions=directions, nears=nears, fars=fars, hit=hit, depth=ray_depth,
                valid=(ray_depth > 0) & hit, z_to_ray=flat(z_to_ray), view_index=flat(view_index),
                pixels=flat(torch.stack([rows, cols], -1)))


def gather_pixels(images: torch.Tensor, rays: Rays) -> torch.Tensor:
    """Values of per-view maps ``images`` [B, V, C, H, W] at the rays' pixels → [B, R, C]."""
    b, v, c, h, w = images.shape
    flat = rays.view_index * (h * w) + rays.pixels[..., 0] * w + rays.pixels[..., 1]  # [B, R]
    src = images.permute(0, 1, 3, 4, 2).reshape(b, v * h * w, c)
    return torch.gather(src, 1, flat[..., None].expand(-1, -1, c))


def all_pixel_index(b: int, v: int, h: int, w: int, device) -> torch.Tensor:
    """Every pixel of every view, row-major → [B, V, H * W] (for full-image renders)."""
    return torch.arange(h * w, device=device).view(1, 1, -1).expand(b, v, -1)


__all__ = ["Rays", "sample_pixels", "ray_box", "rays_from_pixels", "gather_pixels", "all_pixel_index"]
