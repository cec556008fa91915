"""Dynamic feature volume (paper Sec. 2.2): V = Conv3D(DeformAttn(Ṽ, M, T)).

Scene bounds are estimated per sample from its depth maps (the paper's "available depth data"):
every valid depth pixel is back-projected to the world, and per axis the box spans the
``bounds_percentile``-th to (100 − ``bounds_percentile``)-th percentile of those points (robust to
a few stray depth readings), widened by ``bounds_margin`` × extent on each side, with a minimum
extent of 1 cm. A sample without any valid depth gets a 2 m cube around its cameras. Measured
on 8-scene, 3-view, 64 px datasets: with p = 0.5 and margin 0.1 the surface of ≥ 99.9 % of
valid-depth rays lies inside the box's [near, far] (objects, rooms, tabletop); with p = 2 only
97.8–99.4 %, so the default is 0.5. The box is
axis-aligned in the dataset's world frame, so voxels are anisotropic (extent / grid per axis)
like the reference code's.

The depth-derived box uses the very views whose depth the renderer is then asked to predict:
a model that learned nothing from the images already gets near/far and the working-frame scale
from the answer (issue 9 measured an untrained model beating the per-view-mean depth baseline).
:func:`camera_bounds` is the leak-free alternative (``bounds_mode="cameras"``): the box spanned by
every view's frustum between a *fixed* near and far depth — per family, from the training split's
depth statistics (:func:`depth_statistics`), the same numbers for every sample — so nothing about
one sample's geometry enters except through its images and poses.

Voxel (i, j, k) of an X×Y×Z grid has its centre at min + (i + 0.5)·size (see render/grid.py).
Voxel queries are learnable positional embeddings [dim, X, Y, Z]; each voxel centre is projected
into every view with K and world2cam = cam2world⁻¹; it is visible in a view when it lies in
front of the camera (z > 1e-4) and inside the image (0 ≤ u < W, 0 ≤ v < H).
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from spa_lite.model.deform_attn import MultiViewDeformableAttention
from spa_lite.utils.validate import check_range


@torch.no_grad()
def backproject_depth(depth: torch.Tensor, K: torch.Tensor, cam2world: torch.Tensor) -> torch.Tensor:
    """World points of every pixel: ``depth`` [B, V, H, W] (z-depth) → [B, V, H*W, 3]."""
    b, v, h, w = depth.shape
    ys, xs = torch.meshgrid(torch.arange(h, device=depth.device, dtype=K.dtype) + 0.5,
                            torch.arange(w, device=depth.device, dtype=K.dtype) + 0.5, indexing="ij")
    uv1 = torch.stack([xs, ys, torch.ones_like(xs)], -1).reshape(1, 1, h * w, 3)
    cam = uv1 @ torch.linalg.inv(K).transpose(-1, -2) * depth.reshape(b, v, h * w, 1)  # [B, V, HW, 3]
    return cam @ cam2world[..., :3, :3].transpose(-1, -2) + cam2world[..., None, :3, 3]


@torch.no_grad()
def scene_bounds(depth: torch.Tensor, K: torch.Tensor, cam2world: torch.Tensor, percentile: float = 0.5,
                 margin: float = 0.1, max_points: int = 65536) -> torch.Tensor:
    """Axis-aligned scene box per sample from valid depth → ``bounds`` [B, 2, 3] = (min, max), metres.

    ``max_points`` caps the points entering the percentile per sample (a fixed stride, so the
    result is deterministic).
    """
    check_range("bounds_percentile", percentile, 0.0, 50.0, hi_inclusive=False)
    check_range("bounds_margin", margin, 0.0)
    pts = backproject_depth(depth, K, cam2world)  # [B, V, HW, 3]
    b = depth.shape[0]
    valid = (depth > 0).reshape(b, -1)
    pts = pts.reshape(b, -1, 3)
    out = []
    q = torch.tensor([percentile / 100.0, 1.0 - percentile / 100.0], device=depth.device, dtype=pts.dtype)
    for i in range(b):
        p = pts[i][valid[i]]
        if p.shape[0] == 0:
            c = cam2world[i, :, :3, 3].mean(0)
            out.append(torch.stack([c - 1.0, c + 1.0]))
            continue
        if p.shape[0] > max_points:
            p = p[:: (p.shape[0] + max_points - 1) // max_points]
        lo_hi = torch.quantile(p, q, dim=0)  # [2, 3]
        centre = lo_hi.mean(0)
        half = ((lo_hi[1] - lo_hi[0]) * (0.5 + margin)).clamp(min=0.005)
        out.append(torch.stack([centre - half, centre + half]))
    return torch.stack(out)


@torch.no_grad()
def camera_bounds(K: torch.Tensor, cam2world: torch.Tensor, height: int, width: int, near: torch.Tensor,
                  far: torch.Tensor, margin: float = 0.0) -> torch.Tensor:
    """Axis-aligned box [B, 2, 3] around every view's frustum between z-depths ``near`` and ``far`` [B].

    The frustum of a view between two depths is the convex hull of its image corners back-projected
    to both depths, so the box of those 8 points per view, over all views, contains it exactly.
    Widened by ``margin`` × extent on each side like :func:`scene_bounds`.
    """
    check_range("bounds_margin", margin, 0.0)
    dt = K.dtype
    corners = torch.tensor([[0.0, 0.0], [width, 0.0], [0.0, height], [width, height]], device=K.device, dtype=dt)
    uv1 = torch.cat([corners, torch.ones(4, 1, device=K.device, dtype=dt)], -1)  # [4, 3]
    rays = uv1 @ torch.linalg.inv(K).transpose(-1, -2)  # [B, V, 4, 3] camera frame, z = 1
    z = torch.stack([near, far], -1).to(dt)  # [B, 2]
    cam = rays[:, :, None] * z[:, None, :, None, None]  # [B, V, 2, 4, 3]
    b, v = K.shape[:2]
    cam = cam.reshape(b, v, 8, 3)
    pts = cam @ cam2world[..., :3, :3].transpose(-1, -2) + cam2world[..., None, :3, 3]  # [B, V, 8, 3]
    pts = pts.reshape(b, -1, 3)
    lo, hi = pts.amin(1), pts.amax(1)
    centre, half = (lo + hi) / 2, ((hi - lo) * (0.5 + margin)).clamp(min=0.005)
    return torch.stack([centre - half, centre + half], 1)


@torch.no_grad()
def depth_statistics(dataset, percentile: float = 0.5, max_samples: int | None = None
                     ) -> dict[str, list[float]]:
    """Per family of a dataset split: [near, far, mean] of its valid z-depths (metres).

    near / far are the ``percentile``-th and (100 − ``percentile``)-th percentiles over every valid
    pixel of (up to ``max_samples``) samples; what ``bounds_mode="cameras"`` uses for every sample
    of that family. Computed on the training split only.
    """
    check_range("bounds_percentile", percentile, 0.0, 50.0, hi_inclusive=False)
    per: dict[str, list[torch.Tensor]] = {}
    n = len(dataset) if max_samples is None else min(len(dataset), max_samples)
    for i in range(n):
        s = dataset[i]
        d = s["depth"][s["depth"] > 0]
        if d.numel():
            per.setdefault(str(s.get("family", "*")), []).append(d.flatten()[:: max(1, d.numel() // 4096)])
    if not per:
        raise ValueError("depth_statistics: the dataset has no valid depth pixel")
    q = torch.tensor([percentile / 100.0, 1.0 - percentile / 100.0], dtype=torch.float64)
    out = {}
    for fam, parts in sorted(per.items()):
        d = torch.cat(parts).double()
        lo, hi = torch.quantile(d, q).tolist()
        out[fam] = [round(lo, 4), round(hi, 4), round(float(d.mean()), 4)]
    return out


def voxel_centers(bounds: torch.Tensor, grid: tuple[int, int, int]) -> torch.Tensor:
    """Centres of an X×Y×Z grid in each box ``bounds`` [B, 2, 3] → [B, X*Y*Z, 3] (x slowest, z fastest)."""
    axes = [(torch.arange(n, device=bounds.device, dtype=bounds.dtype) + 0.5) / n for n in grid]
    f = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(1, -1, 3)  # [1, M, 3] in (0, 1)
    return bounds[:, None, 0] + f * (bounds[:, None, 1] - bounds[:, None, 0])


def project_points(points: torch.Tensor, K: torch.Tensor, cam2world: torch.Tensor, height: int, width: int
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Project world ``points`` [B, M, 3] into views (``K`` [B, V, 3, 3], ``cam2world`` [B, V, 4, 4]).

    Returns pixel ``uv`` [B, V, M, 2] (pixel centres at integer + 0.5), camera z [B, V, M] and
    ``visible`` [B, V, M] (z > 1e-4 and inside the image).
    """
    rot, trans = cam2world[..., :3, :3], cam2world[..., :3, 3]
    cam = (points[:, None] - trans[:, :, None]) @ rot  # world2cam = [Rᵀ | −Rᵀt]; row-vector form
    z = cam[..., 2]
    pix = cam @ K.transpose(-1, -2)
    uv = pix[..., :2] / z.clamp(min=1e-6)[..., None]
    visible = (z > 1e-4) & (uv[..., 0] >= 0) & (uv[..., 0] < width) & (uv[..., 1] >= 0) & (uv[..., 1] < height)
    return uv, z, visible


class ViewVariance(nn.Module):
    """A photo-consistency cue the paper's volume does not have (``SPAConfig.view_variance``).

    Per voxel: the variance, across the views that see it, of (1×1-projected) features sampled
    bilinearly at the voxel's projection, plus the share of views that see it — MVSNet's variance
    cost volume. On a surface all views see the same point (low variance); in free space or behind
    a surface they see different ones. Deformable attention only forms a weighted *mean* over views,
    from which that agreement cannot be read off (measured, issue 9: with raw RGB as the features,
    rendered depth was no better than with the features replaced by their mean).
    """

    def __init__(self, feature_dim: int, dim: int, stat_dim: int = 16) -> None:
        super().__init__()
        check_range("stat_dim", stat_dim, 1, integer=True)
        self.proj_in = nn.Conv2d(feature_dim, stat_dim, 1)
        self.proj_out = nn.Linear(stat_dim + 1, dim)
        nn.init.zeros_(self.proj_out.weight)  # starts as a no-op on the attention's volume
        nn.init.zeros_(self.proj_out.bias)

    def forward(self, feature_maps: torch.Tensor, uv: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
        """``feature_maps`` [B, V, C, H, W], pixel ``uv`` [B, V, M, 2], ``visible`` [B, V, M] → [B, M, dim]."""
        b, v, c, h, w = feature_maps.shape
        f = self.proj_in(feature_maps.reshape(b * v, c, h, w))  # [B·V, S, H, W]
        size = torch.tensor([w, h], device=uv.device, dtype=uv.dtype)
        grid = (uv / size * 2.0 - 1.0).reshape(b * v, -1, 1, 2)  # align_corners=False pixel centres
        s = F.grid_sample(f, grid.to(f.dtype), mode="bilinear", padding_mode="border", align_corners=False)
        s = s[..., 0].reshape(b, v, -1, uv.shape[2])  # [B, V, S, M]
        wgt = visible.to(s.dtype)[:, :, None]  # [B, V, 1, M]
        n = wgt.sum(1).clamp(min=1.0)  # [B, 1, M]
        mean = (s * wgt).sum(1) / n
        var = ((s - mean[:, None]) ** 2 * wgt).sum(1) / n  # [B, S, M]; 0 for a voxel one view sees
        share = wgt.sum(1) / v  # [B, 1, M]: how many views the variance is over
        return self.proj_out(torch.cat([var, share], 1).transpose(1, 2))


class FeatureVolume(nn.Module):
    """Learnable voxel queries → multi-view deformable attention (+ optional view variance) → Conv3D refine
    → [B, dim, X, Y, Z]."""

    def __init__(self, grid: tuple[int, int, int], dim: int, feature_dim: int, num_heads: int = 4,
                 num_points: int = 4, key_from_values: bool = False, view_variance: bool = False) -> None:
        super().__init__()
        for name, n in zip(("grid_x", "grid_y", "grid_z"), grid):
            check_range(name, n, 1, integer=True)
        self.grid = tuple(grid)
        self.dim = dim
        self.query = nn.Parameter(torch.randn(dim, *self.grid) * 0.02)  # learnable positional embedding
        self.attn = MultiViewDeformableAttention(dim, feature_dim, num_heads, num_points, key_from_values)
        self.variance = ViewVariance(feature_dim, dim) if view_variance else None
        self.norm = nn.LayerNorm(dim)
        self.refine = nn.Sequential(nn.Conv3d(dim, dim, 3, padding=1), nn.GELU())

    def forward(self, feature_maps: torch.Tensor, K: torch.Tensor, cam2world: torch.Tensor,
                bounds: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """``feature_maps`` [B, V, C, H, W], ``bounds`` [B, 2, 3] (metres) → volume [B, dim, X, Y, Z]
        and ``info`` with ``seen`` [B, X*Y*Z] (some view sees the voxel)."""
        b, v, _, h, w = feature_maps.shape
        centres = voxel_centers(bounds, self.grid)  # [B, M, 3]
        uv, _, visible = project_points(centres, K, cam2world, h, w)
        q = self.query.flatten(1).t()[None].expand(b, -1, -1)  # [B, M, dim]
        att, seen = self.attn(q, uv, visible, feature_maps)
        x = q + att
        if self.variance is not None:
            x = x + self.variance(feature_maps, uv, visible)
        x = self.norm(x)  # [B, M, dim]
        # [B, dim, X, Y, Z] as a view of the [B, M, dim] memory (channels_last_3d): no copy, and
        # mkldnn's 3D convolutions run faster in that layout
        x = x.view(b, *self.grid, self.dim).permute(0, 4, 1, 2, 3)
        return self.refine(x), {"seen": seen}


__all__ = ["FeatureVolume", "ViewVariance", "scene_bounds", "camera_bounds", "depth_statistics", "voxel_centers", "project_points", "backproject_depth"]
