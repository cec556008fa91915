"""Geometric checks on a sample: cross-view depth agreement and fused point clouds.

Used by the data-tour notebook to *show* that depth, K and cam2world agree; the tests
in ``tests/test_data_geometry.py`` keep their own independent implementation.
"""
from __future__ import annotations

import numpy as np

from spa_lite.data.cameras import backproject, project


def _np(x) -> np.ndarray:
    return x.detach().cpu().numpy().astype(np.float64) if hasattr(x, "detach") else np.asarray(x, np.float64)


def _bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray, edge: float = 1.03) -> np.ndarray:
    """Bilinear lookup at continuous pixel coords (centres at +0.5); NaN near invalid pixels or depth edges."""
    H, W = img.shape
    x, y = u - 0.5, v - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    ok = (x0 >= 0) & (y0 >= 0) & (x0 < W - 1) & (y0 < H - 1)
    x0, y0 = np.clip(x0, 0, W - 2), np.clip(y0, 0, H - 2)
    fx, fy = x - x0, y - y0
    q = np.stack([img[y0, x0], img[y0, x0 + 1], img[y0 + 1, x0], img[y0 + 1, x0 + 1]])  # [4, N]
    ok &= (q > 0).all(0) & (q.max(0) / np.maximum(q.min(0), 1e-9) < edge)
    val = q[0] * (1 - fx) * (1 - fy) + q[1] * fx * (1 - fy) + q[2] * (1 - fx) * fy + q[3] * fx * fy
    return np.where(ok, val, np.nan)


def view_agreement(sample: dict, a: int, b: int, tol: float = 0.01, occlusion: float = 0.05) -> tuple[float, int]:
    """(fraction within ``tol`` relative depth, number) of view a's pixels co-visible in view b.

    View a's valid depth is back-projected to the world, projected into b and compared with
    b's depth (bilinear in inverse depth, away from depth edges). Co-visible: b sees the
    same semantic class at that pixel and the point is not behind b's surface by more than
    ``occlusion`` (else something hides it in b). Self-occlusion of one object closer
    than ``occlusion`` still counts as a miss, so wide-baseline pairs of the objects family
    score lower; neighbouring views along a trajectory are the fair test.
    """
    d_a = _np(sample["depth"][a])
    K, T = _np(sample["K"]), _np(sample["cam2world"])
    pts = backproject(d_a, K[a], T[a])[d_a > 0]  # [N, 3]
    uv, z = project(pts, K[b], T[b])
    # interpolate inverse depth: it is exactly linear in the image for a plane
    inv_b = _bilinear(1.0 / np.maximum(_np(sample["depth"][b]), 1e-9) * (_np(sample["depth"][b]) > 0),
                      uv[:, 0], uv[:, 1])
    d_b = 1.0 / inv_b
    seen = np.isfinite(d_b) & (z > 0)
    seen &= z < d_b * (1 + occlusion)
    H, W = d_a.shape
    sem_a = np.asarray(sample["semantic"][a])[d_a > 0]
    jb = np.clip(np.floor(uv[:, 0]).astype(int), 0, W - 1)
    ib = np.clip(np.floor(uv[:, 1]).astype(int), 0, H - 1)
    seen &= np.asarray(sample["semantic"][b])[ib, jb] == sem_a
    rel = np.abs(z[seen] - d_b[seen]) / d_b[seen]
    return (float((rel < tol).mean()) if rel.size else 0.0), int(seen.sum())


def fuse_views(sample: dict, stride: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All views' valid pixels as world points: (xyz [N, 3], rgb [N, 3] in [0, 1], view id [N])."""
    pts, cols, vids = [], [], []
    K, T = _np(sample["K"]), _np(sample["cam2world"])
    for v in range(sample["depth"].shape[0]):
        d = _np(sample["depth"][v])
        m = (d > 0)[::stride, ::stride]
        pts.append(backproject(d, K[v], T[v])[::stride, ::stride][m])
        cols.append(_np(sample["rgb"][v]).transpose(1, 2, 0)[::stride, ::stride][m])
        vids.append(np.full(int(m.sum()), v))
    return np.concatenate(pts), np.concatenate(cols), np.concatenate(vids)
