"""Camera models, poses and trajectories (pure numpy; no rendering here).

Conventions (used by every family and stored in every sample):

* **World frame**: MuJoCo's world frame of the scene — metres, z up. Procedural
  families put the floor at z = 0; Meta-World keeps its own frame (table top at z = 0,
  table centre at (0, 0.6, 0), floor at z ≈ -0.91).
* **Camera axes**: OpenCV — x right, y down, z forward (the optical axis).
  ``cam2world`` [4, 4] maps camera coordinates to world coordinates:
  ``X_world = R @ X_cam + t`` with ``R = cam2world[:3, :3]``, ``t = cam2world[:3, 3]``.
  MuJoCo cameras look along their -z with y up, so ``R_mujoco = R_opencv @ diag(1, -1, -1)``.
* **Intrinsics**: pinhole, square pixels, principal point at the image centre:
  ``K = [[f, 0, W/2], [0, f, H/2], [0, 0, 1]]`` with ``f = 0.5 H / tan(fovy / 2)``.
  Continuous pixel coordinates put the *centre* of pixel (row i, column j) at
  ``(u, v) = (j + 0.5, i + 0.5)`` (OpenGL's convention, which MuJoCo renders with),
  so the image spans u, v in [0, W] x [0, H].
* **Depth**: z-depth (distance along the optical axis, the RGB-D standard), metres,
  0 where no geometry was hit. A pixel back-projects to
  ``X_cam = depth * K^-1 @ (j + 0.5, i + 0.5, 1)``.

View selection follows the paper's Appendix E.1: a scene has a camera trajectory of
``frames`` frames; a sample takes a uniformly random start frame and then ``views``
frames at a fixed ``interval`` (ScanNet: interval 8, ScanNet++/S3DIS: 5,
Hypersim/ADT: 1, i.e. continuous frames). The paper draws the number of views (1–8)
per iteration; here a dataset fixes ``views`` so samples stack into batches — a
trainer may use a random subset of a sample's views.

A second rule, ``view_sampling="window"`` (:func:`select_views_window`), takes ``views``
*distinct* random frames inside a window of ``window`` consecutive frames with a random
start. On the ``objects`` orbit (one full turn over ``frames`` frames) a window of
``frames // 4 + 1`` frames spans a nominal quarter turn (90°), so view pairs are between
one step and ~90° of azimuth apart, at uneven spacings: what the pose probe's default
protocol uses, because a fixed interval on a random-direction orbit gives a handful of
repeated relative angles, and near-180° pairs whose quaternion target flips sign.
"""
from __future__ import annotations

import math

import numpy as np

# MuJoCo camera axes (x right, y up, looking along -z) <-> OpenCV (x right, y down, z fwd).
CV_TO_MUJOCO = np.diag([1.0, -1.0, -1.0])


def intrinsics(fovy_deg: float, size: int) -> np.ndarray:
    """Pinhole K [3, 3] of a square ``size`` x ``size`` image with vertical field of view."""
    f = 0.5 * size / math.tan(math.radians(fovy_deg) / 2.0)
    c = size / 2.0  # pixel centres at integer + 0.5: the optical axis hits u = W/2
    return np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """OpenCV cam2world [4, 4] of a camera at ``eye`` looking at ``target`` (world z up)."""
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    n = np.linalg.norm(x)
    if n < 1e-8:  # looking straight up/down: any right vector works, pick world x
        x = np.array([1.0, 0.0, 0.0])
    else:
        x /= n
    y = np.cross(z, x)  # points down in the image
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def spherical_eye(center, distance: float, azimuth_rad: float, elevation_rad: float) -> np.ndarray:
    """A point at ``distance`` from ``center`` with azimuth about world z and elevation above xy."""
    c = np.asarray(center, dtype=np.float64)
    return c + distance * np.array([math.cos(elevation_rad) * math.cos(azimuth_rad),
                                    math.cos(elevation_rad) * math.sin(azimuth_rad),
                                    math.sin(elevation_rad)])


def select_views(rng: np.random.Generator, frames: int, views: int, interval: int) -> np.ndarray:
    """Frame ids of one sample: random start, then ``views`` frames ``interval`` apart (App. E.1)."""
    span = (views - 1) * interval
    assert span < frames, (frames, views, interval)  # validated where parameters enter
    start = int(rng.integers(0, frames - span))
    return start + interval * np.arange(views, dtype=np.int64)


def select_views_window(rng: np.random.Generator, frames: int, views: int, window: int) -> np.ndarray:
    """Frame ids of one sample: ``views`` distinct random frames (ascending) inside a window of
    ``window`` consecutive frames whose start is uniformly random."""
    assert views <= window <= frames, (frames, views, window)  # validated where parameters enter
    start = int(rng.integers(0, frames - window + 1))
    picks = np.sort(rng.choice(window, size=views, replace=False))
    return start + picks.astype(np.int64)


def smooth_noise(rng: np.random.Generator, frames: int, harmonics: int = 3) -> np.ndarray:
    """A smooth random signal [frames] in about [-1, 1]: a few random low-frequency sines."""
    t = np.linspace(0.0, 1.0, frames)
    out = np.zeros(frames)
    for k in range(1, harmonics + 1):
        out += rng.normal() / k * np.sin(2 * math.pi * k * t + rng.uniform(0, 2 * math.pi))
    return out / max(1e-8, np.abs(out).max())


def project(points_world: np.ndarray, K: np.ndarray, cam2world: np.ndarray):
    """Project world points [N, 3] → (pixel uv [N, 2] in the (j+0.5, i+0.5) convention, z [N])."""
    w2c = np.linalg.inv(cam2world)
    pc = points_world @ w2c[:3, :3].T + w2c[:3, 3]  # [N, 3]
    z = pc[:, 2]
    uv = (pc @ K.T)[:, :2] / np.where(np.abs(z) < 1e-12, 1e-12, z)[:, None]
    return uv, z


def backproject(depth: np.ndarray, K: np.ndarray, cam2world: np.ndarray) -> np.ndarray:
    """World points [H, W, 3] of a z-depth map [H, W] (invalid pixels give the camera centre)."""
    H, W = depth.shape
    j, i = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    pix = np.stack([j, i, np.ones_like(j)], axis=-1)  # [H, W, 3]
    rays = pix @ np.linalg.inv(K).T  # [H, W, 3], z = 1
    pc = rays * depth[..., None]
    return pc @ cam2world[:3, :3].T + cam2world[:3, 3]
