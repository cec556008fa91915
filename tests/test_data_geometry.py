"""Geometry of the generated data: analytic depth of a sphere, projection, cross-view consistency."""
from __future__ import annotations

import numpy as np
import pytest

from spa_lite.data import build_dataset, load_dataset
from spa_lite.data.cameras import backproject, intrinsics, look_at, project
from spa_lite.data.classes import CLASS_IDS
from spa_lite.data.mjcf import SceneBuilder
from spa_lite.data.render import ViewRenderer
from spa_lite.data.checks import _bilinear as bilinear  # the library's edge-aware lookup

SIZE = 96
FOVY = 55.0
CENTER = np.array([0.35, 0.25, 1.1])
RADIUS = 0.4


def _sphere_view(eye, target):
    rng = np.random.default_rng(0)
    b = SceneBuilder(fovy=FOVY, extent=6.0)
    b.geom("floor", "plane", [3, 3, 0.1], [0, 0, 0], b.material(rng))
    b.geom("ball", "sphere", [RADIUS], CENTER, b.material(rng, plain=True))
    b.light([0, 0, 3])
    model, data, table = b.compile()
    model.vis.quality.numslices = 256  # fine tessellation: the sphere is a mesh to OpenGL
    model.vis.quality.numstacks = 256
    T = look_at(eye, target)
    with ViewRenderer(model, data, table, SIZE, FOVY) as vr:
        rgb, depth, sem = vr.render(T)
    return T, rgb, depth, sem


def _analytic_sphere(K, T):
    """Per-pixel z-depth of the ray–sphere intersection (inf where the ray misses)."""
    j, i = np.meshgrid(np.arange(SIZE) + 0.5, np.arange(SIZE) + 0.5)
    rays_cam = np.stack([j, i, np.ones_like(j)], -1) @ np.linalg.inv(K).T  # z = 1
    d = rays_cam @ T[:3, :3].T  # world directions scaled so that the camera z step is 1
    oc = T[:3, 3] - CENTER
    a, b, c = (d * d).sum(-1), 2 * d @ oc, oc @ oc - RADIUS**2
    disc = b * b - 4 * a * c
    s = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)  # parameter along d = z-depth
    return np.where(disc > 0, s, np.inf)


@pytest.mark.parametrize("eye,target", [([0.6, -2.6, 1.7], [0.0, 0.3, 0.9]),  # sphere off-axis
                                        ([-1.5, 1.8, 0.9], [0.35, 0.25, 1.1])])  # sphere centred
def test_sphere_renders_its_analytic_z_depth(eye, target):
    T, _, depth, sem = _sphere_view(eye, target)
    K = intrinsics(FOVY, SIZE)
    z = _analytic_sphere(K, T)
    hit = np.isfinite(z)
    ball = sem == CLASS_IDS["ball"]
    # silhouettes agree (only boundary pixels may differ) → K and cam2world are right
    iou = (hit & ball).sum() / (hit | ball).sum()
    assert iou > 0.97, iou
    inner = hit & ball & np.isfinite(np.roll(z, 1, 0)) & np.isfinite(np.roll(z, -1, 0)) \
        & np.isfinite(np.roll(z, 1, 1)) & np.isfinite(np.roll(z, -1, 1))
    rel = np.abs(depth[inner] - z[inner]) / z[inner]
    assert np.median(rel) < 5e-4 and np.quantile(rel, 0.99) < 3e-3, (np.median(rel), rel.max())
    # it is z-depth, not the distance along the ray (which is larger off-axis)
    j, i = np.nonzero(inner)[1] + 0.5, np.nonzero(inner)[0] + 0.5
    ray_len = z[inner] * np.sqrt(1 + ((j - K[0, 2]) / K[0, 0]) ** 2 + ((i - K[1, 2]) / K[1, 1]) ** 2)
    assert np.median(np.abs(depth[inner] - ray_len) / ray_len) > 10 * np.median(rel) or \
        np.abs(ray_len - z[inner]).max() < 1e-3  # centred sphere: both nearly equal
    # the projected centre falls where the sphere appears (within a pixel)
    uv, zc = project(CENTER[None], K, T)
    ys, xs = np.nonzero(ball)
    assert zc[0] > 0
    assert abs(xs.mean() + 0.5 - uv[0, 0]) < 1.0 and abs(ys.mean() + 0.5 - uv[0, 1]) < 1.0
    assert depth[~ball & (sem == 0)].max(initial=0) == 0  # void has depth 0


def test_backproject_inverts_project():
    rng = np.random.default_rng(1)
    K = intrinsics(60, 64)
    T = look_at([1, -2, 1.5], [0, 0, 0.5])
    depth = rng.uniform(0.5, 5, (64, 64))
    pts = backproject(depth, K, T).reshape(-1, 3)
    uv, z = project(pts, K, T)
    j, i = np.meshgrid(np.arange(64) + 0.5, np.arange(64) + 0.5)
    assert np.allclose(z, depth.reshape(-1)) and np.allclose(uv, np.stack([j, i], -1).reshape(-1, 2))
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3)) and np.linalg.det(T[:3, :3]) > 0
    # OpenCV axes: the camera's z looks at the target, its y points down (world z up)
    assert T[:3, 2] @ (np.array([0, 0, 0.5]) - T[:3, 3]) > 0 and T[2, 1] < 0


def _agreement(sample, a, b):
    """Fraction of co-visible pixels of view a whose depth, seen from b, matches b's (1 %)."""
    d_a = sample["depth"][a].numpy().astype(np.float64)
    K, T = sample["K"].numpy().astype(np.float64), sample["cam2world"].numpy().astype(np.float64)
    pts = backproject(d_a, K[a], T[a])[d_a > 0]
    uv, z = project(pts, K[b], T[b])
    depth_b = sample["depth"][b].numpy().astype(np.float64)
    inv_b = np.where(depth_b > 0, 1.0 / np.maximum(depth_b, 1e-9), 0.0)  # linear in the image for planes
    d_b = 1.0 / bilinear(inv_b, uv[:, 0], uv[:, 1])
    seen = np.isfinite(d_b) & (z > 0)
    seen &= z < d_b * 1.05  # farther than b's surface by > 5 %: occluded in b, not co-visible
    # same class where it lands in b (else an occluder of another class is in the way)
    ib = np.clip(np.floor(uv[:, 1]).astype(int), 0, d_a.shape[0] - 1)
    jb = np.clip(np.floor(uv[:, 0]).astype(int), 0, d_a.shape[1] - 1)
    seen &= sample["semantic"][b].numpy()[ib, jb] == sample["semantic"][a].numpy()[d_a > 0]
    rel = np.abs(z[seen] - d_b[seen]) / d_b[seen]
    return (float((rel < 0.01).mean()) if rel.size else 0.0), int(seen.sum())


@pytest.mark.parametrize("family", ["rooms", "tabletop", "objects", "metaworld"])
def test_backprojection_agrees_across_views(family, tmp_path):
    path = build_dataset(family=family, scenes=2, views=3, size=64, seed=3, out=tmp_path / family,
                         progress=False)
    ds = load_dataset(path)
    checked = 0
    for s in ds:
        for a, b in [(0, 1), (1, 2), (0, 2)]:
            frac, n = _agreement(s, a, b)
            if n < 200:  # too little overlap to judge this pair
                continue
            assert frac >= 0.95, (family, s["scene_id"], a, b, frac, n)
            checked += 1
    assert checked >= 2, checked


def test_wrong_pose_breaks_agreement(tmp_path):
    """The check above can fail: a 3 cm camera shift or a 1-pixel principal-point error is caught."""
    path = build_dataset(family="objects", scenes=1, views=3, size=64, seed=3, out=tmp_path / "o",
                         progress=False)
    s = load_dataset(path)[0]
    good, _ = _agreement(s, 0, 1)
    shifted = dict(s, cam2world=s["cam2world"].clone())
    shifted["cam2world"][1, :3, 3] += shifted["cam2world"][1, :3, 0] * 0.03  # 3 cm to the right
    off_centre = dict(s, K=s["K"].clone())
    off_centre["K"][:, 0, 2] += 1.0  # principal point one pixel off
    flipped = dict(s, cam2world=s["cam2world"].clone())
    flipped["cam2world"][:, :3, 1:3] *= -1  # MuJoCo/OpenGL axes mistaken for OpenCV
    assert good >= 0.95
    for wrong in (shifted, off_centre, flipped):
        assert _agreement(wrong, 0, 1)[0] < 0.95, wrong is flipped
