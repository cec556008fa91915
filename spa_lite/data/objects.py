"""``objects``: one compound object on a turntable, seen from an orbit (a NAVI analogue).

The object is 2–5 random primitives (box / sphere / cylinder / capsule / ellipsoid) with
random sizes, colours and textures, standing on a turntable (a flat cylinder, top at
0.05 m) in the middle of a textured floor inside a large backdrop room (so most pixels
have depth). The camera orbits once around the object: the azimuth covers a full turn
(random start and direction, slightly uneven steps), the elevation varies between about
5° and 65° and the distance between about 0.5 and 1.4 m, so any two views of a scene
differ in relative rotation *and* translation — what the camera-pose probe needs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from spa_lite.data.cameras import look_at, smooth_noise, spherical_eye
from spa_lite.data.mjcf import SceneBuilder
from spa_lite.data.props import add_compound
from spa_lite.data.scene import Scene


@dataclass
class ObjectsOptions:
    """Options of the objects family."""

    fovy: float = 45.0  # vertical field of view, degrees (object-centric, narrower)

    def __post_init__(self):
        if not (isinstance(self.fovy, (int, float)) and 20 <= self.fovy <= 120):
            raise ValueError(f"fovy={self.fovy!r} is out of range; allowed: [20, 120] degrees")


def make_scene(rng: np.random.Generator, frames: int, opts: ObjectsOptions) -> Scene:
    R = rng.uniform(2.5, 4.0)  # backdrop half-size
    b = SceneBuilder(fovy=opts.fovy, extent=2 * R, znear=0.02 / (2 * R), zfar=4.0,
                     headlight=rng.uniform(0.3, 0.5))
    b.geom("floor", "plane", [R, R, 0.05], [0, 0, 0], b.material(rng, repeat=rng.uniform(1, 6)))
    wall = b.material(rng, repeat=rng.uniform(0.5, 3))
    for sx in (-1, 1):
        b.geom("wall", "box", [0.05, R + 0.1, 1.5], [sx * (R + 0.05), 0, 1.5], wall)
        b.geom("wall", "box", [R + 0.1, 0.05, 1.5], [0, sx * (R + 0.05), 1.5], wall)
    b.light([rng.uniform(-1, 1), rng.uniform(-1, 1), 2.5], diffuse=rng.uniform(0.3, 0.6))
    tt_h = 0.05
    b.geom("turntable", "cylinder", [rng.uniform(0.2, 0.3), tt_h / 2], [0, 0, tt_h / 2],
           b.material(rng, builtin="flat", mark_prob=0.8))
    size = rng.uniform(0.08, 0.15)
    top = add_compound(b, rng, tt_h, "object", size=size)
    center = np.array([0.0, 0.0, 0.5 * (tt_h + top)])

    steps = rng.uniform(0.7, 1.3, frames)
    az = rng.uniform(0, 2 * math.pi) + (1 if rng.random() < 0.5 else -1) * 2 * math.pi * (
        np.cumsum(steps) - steps[0]) / steps.sum()
    el = np.radians(35 + 25 * smooth_noise(rng, frames, harmonics=2) + rng.uniform(-5, 5))
    dist = (0.95 + 0.3 * smooth_noise(rng, frames, harmonics=2)) * (size / 0.12) ** 0.5
    jitter = 0.02 * np.stack([smooth_noise(rng, frames) for _ in range(3)], axis=-1)
    cams = np.stack([look_at(spherical_eye(center, d, a, e), center + j)
                     for d, a, e, j in zip(dist, az, el, jitter)])  # [T, 4, 4]
    model, data, table = b.compile()
    return Scene(model, data, table, cams, opts.fovy,
                 meta={"object_size": round(float(size), 4), "object_top": round(float(top), 4)})
