"""``tabletop``: a table with 3–8 small objects seen from robot-like viewpoints.

A robot-lab analogue. The table (top at 0.72–0.8 m) stands in a textured lab room (floor,
four walls, so the background has depth). The camera moves on a smooth arc in front of
the table, 0.6–1.3 m from the look-at point near the table centre, at 25–70° elevation,
sweeping 40–140° of azimuth — the range a wrist / shoulder / third-person robot camera
covers.

``diversity="low"`` is the single-lab setting (like RH20T): the room, table, textures and
lighting are the same for every scene (drawn from a fixed seed); only the objects, their
layout and the camera path change. ``"high"`` draws everything per scene.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from spa_lite.data.cameras import look_at, smooth_noise, spherical_eye
from spa_lite.data.mjcf import SceneBuilder
from spa_lite.data.props import PROPS, add_prop
from spa_lite.data.scene import Scene
from spa_lite.utils.validate import check_choice

LOW_DIVERSITY_SEED = 20250101  # the one lab of diversity="low"


@dataclass
class TabletopOptions:
    """Options of the tabletop family."""

    diversity: Literal["low", "high"] = "high"  # "low": one fixed lab/table/lighting
    fovy: float = 55.0  # vertical field of view, degrees (RealSense-like)

    def __post_init__(self):
        check_choice("diversity", self.diversity, ["low", "high"])
        if not (isinstance(self.fovy, (int, float)) and 20 <= self.fovy <= 120):
            raise ValueError(f"fovy={self.fovy!r} is out of range; allowed: [20, 120] degrees")


def make_scene(rng: np.random.Generator, frames: int, opts: TabletopOptions) -> Scene:
    env_rng = np.random.default_rng(LOW_DIVERSITY_SEED) if opts.diversity == "low" else rng
    W, D = env_rng.uniform(3.0, 6.0), env_rng.uniform(3.0, 6.0)
    Hh = 2.8
    b = SceneBuilder(fovy=opts.fovy, extent=max(W, D), znear=0.02 / max(W, D), zfar=4.0,
                     headlight=env_rng.uniform(0.25, 0.45))
    b.geom("floor", "plane", [W / 2, D / 2, 0.05], [0, 0, 0], b.material(env_rng, repeat=env_rng.uniform(1, 4)))
    wall = b.material(env_rng, repeat=env_rng.uniform(0.3, 2))
    for sx in (-1, 1):
        b.geom("wall", "box", [0.05, D / 2 + 0.1, Hh / 2], [sx * (W / 2 + 0.05), 0, Hh / 2], wall)
    for sy in (-1, 1):
        b.geom("wall", "box", [W / 2 + 0.1, 0.05, Hh / 2], [0, sy * (D / 2 + 0.05), Hh / 2], wall)
    for _ in range(2):
        b.light([env_rng.uniform(-1, 1), env_rng.uniform(-1, 1), Hh - 0.2], diffuse=env_rng.uniform(0.3, 0.5))
    tw, td, th = env_rng.uniform(0.45, 0.8), env_rng.uniform(0.35, 0.5), env_rng.uniform(0.72, 0.8)
    tmat = b.material(env_rng, repeat=env_rng.uniform(1, 4), mark_prob=0.2)
    b.geom("table", "box", [tw, td, 0.02], [0, 0, th - 0.02], tmat)
    for sx in (-1, 1):
        for sy in (-1, 1):
            b.geom("table", "box", [0.03, 0.03, (th - 0.04) / 2], [sx * (tw - 0.05), sy * (td - 0.05), (th - 0.04) / 2], tmat)

    n = int(rng.integers(3, 9))
    spots: list[tuple[float, float]] = []
    for _ in range(40):
        if len(spots) >= n:
            break
        x, y = rng.uniform(-0.8, 0.8) * (tw - 0.1), rng.uniform(-0.8, 0.8) * (td - 0.1)
        if any(math.hypot(x - px, y - py) < 0.14 for px, py in spots):
            continue
        add_prop(b, rng, PROPS[int(rng.integers(len(PROPS)))], x, y, th, scale=rng.uniform(0.8, 1.4))
        spots.append((x, y))

    # robot-like arc: the "robot" stands on one long side, the camera sweeps around it
    base_az = rng.uniform(0, 2 * math.pi)
    sweep = math.radians(rng.uniform(40, 140))
    s = np.linspace(-0.5, 0.5, frames)
    az = base_az + sweep * s + 0.1 * smooth_noise(rng, frames)
    el = np.radians(rng.uniform(30, 60) + 10 * smooth_noise(rng, frames))
    dist = rng.uniform(0.75, 1.1) + 0.2 * smooth_noise(rng, frames)
    look = np.array([rng.normal(0, 0.08), rng.normal(0, 0.05), th + 0.04])
    jitter = 0.05 * np.stack([smooth_noise(rng, frames) for _ in range(3)], axis=-1)
    cams = np.stack([look_at(spherical_eye(look, d, a, e), look + j)
                     for d, a, e, j in zip(dist, az, el, jitter)])  # [T, 4, 4]
    model, data, table = b.compile()
    return Scene(model, data, table, cams, opts.fovy,
                 meta={"objects": len(spots), "diversity": opts.diversity,
                       "table_size": [round(float(v), 3) for v in (2 * tw, 2 * td, th)]})
