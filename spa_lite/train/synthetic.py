"""A tiny analytic multi-view dataset: a box-shaped room with a box on the floor.

For tests and benchmarks of the trainer without the data package: every sample follows the
shared sample-dict contract (``rgb`` [V,3,H,W] in [0, 1], z-``depth`` [V,H,W] in metres,
``semantic`` [V,H,W], pixel ``K`` [V,3,3] with pixel centres at integer + 0.5,
``cam2world`` [V,4,4] with OpenCV camera axes), rendered exactly by ray–box intersection.
World frame: z up, floor at z = 0. Classes: 1 floor, 2 wall, 3 ceiling, 4 box.
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch.utils.data import Dataset

ROOM = np.array([[-2.0, -1.5, 0.0], [2.0, 1.5, 2.5]])  # [min, max] corners, metres
FACE_RGB = {1: (0.55, 0.40, 0.25), 2: (0.80, 0.78, 0.70), 3: (0.95, 0.95, 0.95), 4: (0.20, 0.35, 0.75)}


def look_at(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """OpenCV cam-to-world (x right, y down, z forward) looking from ``position`` at ``target``; world z up."""
    f = target - position
    f = f / np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r = r / np.linalg.norm(r)
    d = np.cross(f, r)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = r, d, f, position
    return m


def _render(cam2world: np.ndarray, k: np.ndarray, h: int, w: int, box: np.ndarray):
    j, i = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    dirs_cam = np.stack([(j - k[0, 2]) / k[0, 0], (i - k[1, 2]) / k[1, 1], np.ones_like(j)], -1)  # [H, W, 3], z = 1
    dirs = dirs_cam @ cam2world[:3, :3].T
    o = cam2world[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / dirs
        # room: the ray exits through the nearest far slab
        t_room = np.where(inv > 0, (ROOM[1] - o) * inv, (ROOM[0] - o) * inv)  # [H, W, 3]
        axis = np.argmin(t_room, -1)
        t = np.take_along_axis(t_room, axis[..., None], -1)[..., 0]
        # box: slab entry
        t0, t1 = (box[0] - o) * inv, (box[1] - o) * inv
        tmin, tmax = np.minimum(t0, t1), np.maximum(t0, t1)
        t_in, t_out = tmin.max(-1), tmax.min(-1)
    hit_box = (t_in < t_out) & (t_in > 0) & (t_in < t)
    t = np.where(hit_box, t_in, t)
    pts = o + dirs * t[..., None]
    sem = np.where(axis == 2, np.where(dirs[..., 2] < 0, 1, 3), 2)
    sem = np.where(hit_box, 4, sem)
    rgb = np.zeros((h, w, 3))
    for c, col in FACE_RGB.items():
        rgb[sem == c] = col
    checker = (np.floor(pts * 2.0).sum(-1) % 2)[..., None]  # 0.5 m checkerboard texture
    rgb = np.clip(rgb * (0.75 + 0.25 * checker), 0, 1)
    return rgb, t, sem  # t is z-depth because dirs_cam has z = 1


class SyntheticRooms(Dataset):
    """``scenes`` rooms (box placement varies), ``views`` cameras each, ``size`` px square."""

    def __init__(self, scenes: int = 4, views: int = 3, size: int = 64, seed: int = 0, fov_deg: float = 70.0) -> None:
        self.scenes, self.views, self.size, self.seed = scenes, views, size, seed
        self.fov = math.radians(fov_deg)

    def __len__(self) -> int:
        return self.scenes

    def __getitem__(self, idx: int) -> dict:
        rng = np.random.default_rng([self.seed, idx])
        s = self.size
        f = s / (2 * math.tan(self.fov / 2))
        k = np.array([[f, 0, s / 2], [0, f, s / 2], [0, 0, 1.0]])
        c = rng.uniform([-1.0, -0.7], [1.0, 0.7])
        half = rng.uniform(0.25, 0.5, size=3)
        box = np.array([[c[0] - half[0], c[1] - half[1], 0.0], [c[0] + half[0], c[1] + half[1], 2 * half[2]]])
        out = {k_: [] for k_ in ("rgb", "depth", "semantic", "K", "cam2world")}
        for v in range(self.views):
            ang = rng.uniform(0, 2 * np.pi)
            pos = np.array([1.6 * np.cos(ang), 1.2 * np.sin(ang), rng.uniform(1.0, 1.8)])
            target = np.array([c[0], c[1], half[2]]) + rng.normal(0, 0.2, 3)
            m = look_at(pos, target)
            rgb, depth, sem = _render(m, k, s, s, box)
            out["rgb"].append(rgb.transpose(2, 0, 1))
            out["depth"].append(depth)
            out["semantic"].append(sem)
            out["K"].append(k)
            out["cam2world"].append(m)
        sample = {
            "rgb": torch.tensor(np.stack(out["rgb"]), dtype=torch.float32),
            "depth": torch.tensor(np.stack(out["depth"]), dtype=torch.float32),
            "semantic": torch.tensor(np.stack(out["semantic"]), dtype=torch.int64),
            "K": torch.tensor(np.stack(out["K"]), dtype=torch.float32),
            "cam2world": torch.tensor(np.stack(out["cam2world"]), dtype=torch.float32),
            "family": "synthetic_room", "scene_id": f"synthetic_{self.seed}_{idx}",
            "view_ids": torch.arange(self.views, dtype=torch.int64),
        }
        return sample


__all__ = ["SyntheticRooms", "look_at"]
