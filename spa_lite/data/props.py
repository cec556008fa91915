"""Small objects built from primitives (blocks, balls, cans, bottles, mugs, bowls, compounds).

Shared by ``tabletop`` (objects on a table) and ``objects`` (one compound on a turntable).
Each function adds geoms resting on the plane z = ``z0`` and returns the object's top height.
"""
from __future__ import annotations

import math

import numpy as np

from spa_lite.data.mjcf import SceneBuilder

PROPS = ("block", "ball", "can", "bottle", "mug", "bowl")


def add_prop(b: SceneBuilder, rng: np.random.Generator, kind: str, x: float, y: float, z0: float,
             scale: float = 1.0) -> float:
    """Add one small object of ``kind`` at (x, y) on the plane z0; returns its height."""
    mat = b.material(rng, repeat=rng.uniform(2, 6), mark_prob=0.5)
    yaw = rng.uniform(0, 2 * math.pi)
    s = scale
    if kind == "block":
        h = rng.uniform(0.02, 0.06, 3) * s
        b.geom("block", "box", h, [x, y, z0 + h[2]], mat, euler=(0, 0, yaw))
        return 2 * h[2]
    if kind == "ball":
        r = rng.uniform(0.02, 0.05) * s
        b.geom("ball", "sphere", [r], [x, y, z0 + r], mat)
        return 2 * r
    if kind == "can":
        r, h = rng.uniform(0.02, 0.045) * s, rng.uniform(0.04, 0.08) * s
        b.geom("can", "cylinder", [r, h], [x, y, z0 + h], mat)
        return 2 * h
    if kind == "bottle":
        r, h = rng.uniform(0.02, 0.04) * s, rng.uniform(0.06, 0.1) * s
        b.geom("bottle", "cylinder", [r, h], [x, y, z0 + h], mat)
        b.geom("bottle", "cylinder", [r * 0.4, h * 0.35], [x, y, z0 + 2 * h + h * 0.35], mat)
        return 2.7 * h
    if kind == "mug":
        r, h = rng.uniform(0.03, 0.045) * s, rng.uniform(0.035, 0.05) * s
        b.geom("mug", "cylinder", [r, h], [x, y, z0 + h], mat)
        hx, hy = x + math.cos(yaw) * (r + 0.01 * s), y + math.sin(yaw) * (r + 0.01 * s)
        b.geom("mug", "capsule", [0.008 * s, h * 0.6], [hx, hy, z0 + h], mat, euler=(0, 0, 0))
        return 2 * h
    # bowl: a flattened ellipsoid on a short foot
    r = rng.uniform(0.05, 0.08) * s
    b.geom("bowl", "cylinder", [r * 0.5, 0.005], [x, y, z0 + 0.005], mat)
    b.geom("bowl", "ellipsoid", [r, r, r * 0.4], [x, y, z0 + 0.01 + r * 0.4], mat)
    return 0.01 + 0.8 * r


def add_compound(b: SceneBuilder, rng: np.random.Generator, z0: float, cls: str = "object",
                 size: float = 0.12) -> float:
    """A random compound of 2–5 primitives stacked/attached around the z axis; returns its top."""
    types = ("box", "sphere", "cylinder", "capsule", "ellipsoid")
    n = int(rng.integers(2, 6))
    mats = [b.material(rng, repeat=rng.uniform(2, 8), mark_prob=0.6) for _ in range(int(rng.integers(1, 3)))]
    top = z0
    for k in range(n):
        t = types[int(rng.integers(len(types)))]
        sz = rng.uniform(0.3, 1.0, 3) * size
        mat = mats[k % len(mats)]
        if k == 0:  # the base rests on the turntable
            half_h = sz[2] if t in ("box", "ellipsoid", "cylinder") else sz[0] + (sz[1] if t == "capsule" else 0)
            pos = [0.0, 0.0, z0 + half_h]
            top = z0 + 2 * half_h
            euler = (0.0, 0.0, rng.uniform(0, math.pi))
        else:  # later parts sit on top or stick out sideways
            if rng.random() < 0.5:
                pos = [rng.normal(0, 0.2) * size, rng.normal(0, 0.2) * size, top + 0.5 * sz[2]]
                top = max(top, pos[2] + 0.5 * sz[2])
            else:
                a = rng.uniform(0, 2 * math.pi)
                pos = [math.cos(a) * size * 0.9, math.sin(a) * size * 0.9, rng.uniform(z0 + 0.3 * size, top)]
            euler = tuple(rng.uniform(-math.pi, math.pi, 3))
        size_arg = {"box": sz, "sphere": sz[:1], "cylinder": sz[:2], "capsule": sz[:2], "ellipsoid": sz}[t]
        b.geom(cls, t, size_arg, pos, mat, euler=euler)
    return top
