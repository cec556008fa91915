"""The learned geometry made visible: the SDF's zero level set as a mesh, against the ground truth.

- :func:`sdf_mesh` runs scikit-image's marching cubes on an SDF volume [X, Y, Z] sampled at voxel
  centres ``min + (i + 0.5)·size`` (render/grid.py's convention) in a box given in metres, and
  returns vertices in world metres (the zero level set does not depend on the SDF's units, so a
  volume in the working frame = metres / scale gives the same surface).
- :func:`depth_points` back-projects every valid depth pixel of a sample's views (the ground-truth
  surface as a point cloud, metres), optionally kept inside the scene box.
- :func:`chamfer` is the symmetric Chamfer distance with its two halves: *accuracy* (mean distance
  from mesh vertices to the nearest ground-truth point) and *completeness* (ground truth → mesh),
  via scipy's cKDTree. Lower is better; a field without a zero crossing has no mesh (NaN).
"""
from __future__ import annotations

import math

import numpy as np
import torch


def sdf_mesh(sdf: torch.Tensor, bounds: torch.Tensor, level: float = 0.0) -> tuple[np.ndarray, np.ndarray] | None:
    """Zero level set of ``sdf`` [X, Y, Z] (any units) in the box ``bounds`` [2, 3] (metres).

    Returns (vertices [N, 3] metres, faces [F, 3]) or None when the field does not cross ``level``.
    """
    from skimage.measure import marching_cubes

    vol = sdf.detach().float().cpu().numpy()
    if vol.ndim != 3:
        raise ValueError(f"sdf must be [X, Y, Z], got shape {vol.shape}")
    if not (vol.min() < level < vol.max()):
        return None
    lo, hi = bounds.detach().double().cpu().numpy()
    size = (hi - lo) / np.array(vol.shape)
    verts, faces, _, _ = marching_cubes(vol, level=level, spacing=tuple(size))
    # marching_cubes puts index i at i·spacing; voxel i's centre is at lo + (i + 0.5)·size
    return lo + 0.5 * size + verts, faces


def depth_points(depth: torch.Tensor, K: torch.Tensor, cam2world: torch.Tensor,
                 bounds: torch.Tensor | None = None, max_points: int = 20000) -> np.ndarray:
    """World points [N, 3] (metres) of the valid pixels of views ``depth`` [V, H, W] (a fixed
    stride caps them at ``max_points``), those outside ``bounds`` [2, 3] dropped."""
    from spa_lite.model.volume import backproject_depth

    pts = backproject_depth(depth[None], K[None], cam2world[None])[0].reshape(-1, 3)
    pts = pts[depth.reshape(-1) > 0]
    if bounds is not None:
        inside = ((pts >= bounds[0]) & (pts <= bounds[1])).all(-1)
        pts = pts[inside]
    if pts.shape[0] > max_points:
        pts = pts[:: math.ceil(pts.shape[0] / max_points)]
    return pts.double().cpu().numpy()


def chamfer(pred: np.ndarray | None, truth: np.ndarray) -> dict[str, float]:
    """Accuracy (pred → truth), completeness (truth → pred) and their mean, in the points' units."""
    from scipy.spatial import cKDTree

    if truth.shape[0] == 0:
        raise ValueError("chamfer: the ground-truth point cloud is empty")
    if pred is None or pred.shape[0] == 0:
        return {"accuracy": math.nan, "completeness": math.nan, "chamfer": math.nan}
    acc = float(cKDTree(truth).query(pred)[0].mean())
    comp = float(cKDTree(pred).query(truth)[0].mean())
    return {"accuracy": acc, "completeness": comp, "chamfer": 0.5 * (acc + comp)}


__all__ = ["sdf_mesh", "depth_points", "chamfer"]
