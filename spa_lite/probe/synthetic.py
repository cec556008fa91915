"""A tiny analytic multi-view scene for testing the probe and the consistency score.

A floor plane z = 0 and a sphere, seen by cameras on a ring around the sphere; depth is
ray-cast exactly (z-depth, OpenCV axes, pixel centres at integer + 0.5 — the conventions
of :mod:`spa_lite.data.cameras`), colour is a smooth function of the world point. The
dataset yields contract sample dicts, so everything downstream treats it like
``spa_lite.data``. It needs no rendering library and builds in milliseconds.
"""
from __future__ import annotations

import math

import torch
from torch.utils.data import Dataset


def look_at(eye: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """OpenCV cam2world [4, 4] (float64) of a camera at ``eye`` looking at ``target``, world z up."""
    z = target - eye
    z = z / z.norm()
    x = torch.linalg.cross(z, torch.tensor([0.0, 0.0, 1.0], dtype=z.dtype))
    x = x / x.norm()
    y = torch.linalg.cross(z, x)
    pose = torch.eye(4, dtype=z.dtype)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, eye
    return pose


def intrinsics(size: int, fovy_deg: float = 60.0) -> torch.Tensor:
    f = 0.5 * size / math.tan(math.radians(fovy_deg) / 2)
    return torch.tensor([[f, 0.0, size / 2], [0.0, f, size / 2], [0.0, 0.0, 1.0]], dtype=torch.float64)


def pixel_rays(K: torch.Tensor, cam2world: torch.Tensor, size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """World ray origins [3] and un-normalised directions [H, W, 3] with camera-z component 1."""
    i, j = torch.meshgrid(torch.arange(size, dtype=K.dtype) + 0.5, torch.arange(size, dtype=K.dtype) + 0.5,
                          indexing="ij")
    pix = torch.stack([j, i, torch.ones_like(i)], dim=-1)  # [H, W, 3] (u, v, 1)
    d_cam = pix @ torch.linalg.inv(K).T  # [H, W, 3], z = 1
    return cam2world[:3, 3], d_cam @ cam2world[:3, :3].T


def raycast(K: torch.Tensor, cam2world: torch.Tensor, size: int, center: torch.Tensor, radius: float):
    """z-depth [H, W] (0 = miss) and world points [H, W, 3] of the floor-plus-sphere scene."""
    o, d = pixel_rays(K, cam2world, size)
    # Sphere: |o + s d - c|^2 = r^2, with s the z-depth because d has camera-z 1.
    oc = o - center
    a = (d * d).sum(-1)
    b = 2 * (d * oc).sum(-1)
    c = (oc * oc).sum() - radius ** 2
    disc = b * b - 4 * a * c
    s_sph = torch.where(disc >= 0, (-b - disc.clamp_min(0).sqrt()) / (2 * a), torch.full_like(a, math.inf))
    s_sph = torch.where(s_sph > 1e-6, s_sph, torch.full_like(a, math.inf))
    s_pl = torch.where(d[..., 2] < -1e-9, -o[2] / d[..., 2], torch.full_like(a, math.inf))
    s = torch.minimum(s_sph, s_pl)
    hit = torch.isfinite(s)
    s = torch.where(hit, s, torch.zeros_like(s))
    return s, o + s[..., None] * d


def colour(points: torch.Tensor) -> torch.Tensor:
    """A smooth RGB [.., 3] in [0, 1] of world points (checker-free, so views differ smoothly)."""
    return 0.5 + 0.5 * torch.stack([torch.sin(3 * points[..., 0]), torch.cos(3 * points[..., 1]),
                                    torch.sin(2 * points[..., 2] + 1.0)], dim=-1)


class SyntheticViews(Dataset):
    """``scenes`` samples of ``views`` views each: cameras on a ring (random radius, height, start
    angle, angular step per scene) looking at a sphere of random position and size."""

    def __init__(self, scenes: int = 8, views: int = 3, size: int = 32, seed: int = 0) -> None:
        if views < 1 or scenes < 1:
            raise ValueError(f"scenes={scenes} and views={views} must be >= 1")
        g = torch.Generator().manual_seed(seed)
        u = lambda lo, hi, n=1: lo + (hi - lo) * torch.rand(n, generator=g, dtype=torch.float64)  # noqa: E731
        self.samples = []
        K = intrinsics(size)
        for s in range(scenes):
            radius = float(u(0.3, 0.6))
            center = torch.cat([u(-0.3, 0.3, 2), torch.tensor([radius], dtype=torch.float64)])
            dist, height, start, step = float(u(1.8, 2.6)), float(u(0.6, 1.6)), float(u(0, 2 * math.pi)), float(u(0.2, 0.6))
            poses, rgbs, depths = [], [], []
            for v in range(views):
                ang = start + v * step
                eye = center + torch.tensor([dist * math.cos(ang), dist * math.sin(ang), height], dtype=torch.float64)
                pose = look_at(eye, center + torch.cat([u(-0.1, 0.1, 2), torch.zeros(1, dtype=torch.float64)]))
                depth, pts = raycast(K, pose, size, center, radius)
                rgbs.append(torch.where((depth > 0)[..., None], colour(pts), torch.zeros(3, dtype=torch.float64)))
                depths.append(depth)
                poses.append(pose)
            self.samples.append({
                "rgb": torch.stack(rgbs).permute(0, 3, 1, 2).float(),  # [V, 3, H, W]
                "depth": torch.stack(depths).float(),  # [V, H, W]
                "semantic": (torch.stack(depths) > 0).long(),  # [V, H, W]
                "K": K.float().expand(views, 3, 3).clone(),  # [V, 3, 3]
                "cam2world": torch.stack(poses).float(),  # [V, 4, 4]
                "family": "synthetic", "scene_id": f"synthetic_{seed}_{s}",
                "view_ids": torch.arange(views, dtype=torch.int64)})

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> dict:
        return self.samples[i]


class PaintedViews(Dataset):
    """:class:`SyntheticViews` whose images are rewritten by ``paint(sample) -> rgb [V, 3, H, W]`` (the
    geometry, poses and scene ids untouched): a scene whose images carry a chosen signal — the depth, the
    camera pose — for tests of what a probe can read when the information is there."""

    def __init__(self, paint, scenes: int = 8, views: int = 3, size: int = 32, seed: int = 0) -> None:
        self.base = SyntheticViews(scenes=scenes, views=views, size=size, seed=seed)
        self.paint = paint

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, i: int) -> dict:
        s = dict(self.base[i])
        s["rgb"] = self.paint(s)
        return s


__all__ = ["SyntheticViews", "PaintedViews", "look_at", "intrinsics", "raycast", "pixel_rays", "colour"]
