"""``rooms``: room-scale indoor scenes (a ScanNet / Hypersim analogue; depths ~0.5–8 m).

A box room of random size (3.5–9 m x 3–7 m x 2.4–3.2 m, floor at z = 0) with textured
floor, walls and an optional ceiling, furnished with 4–10 furniture-like compounds of
primitives (tables, chairs, shelves, cabinets, beds, sofas, lamps, boxes) placed in
the band along the walls, with small objects on tables and cabinets and flat panels
(doors, pictures, windows; class "wall") on the walls. The camera walks a smooth closed loop in the free centre of
the room (1.7 m from the walls) at eye height (1.1–1.8 m), turning its head smoothly
(yaw sweeps 120–300°
over the trajectory, pitch -30°..+5°), like a hand-held RGB-D scan.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from spa_lite.data.cameras import look_at, smooth_noise
from spa_lite.data.mjcf import SceneBuilder
from spa_lite.data.props import PROPS, add_prop
from spa_lite.data.scene import Scene

FURNITURE = ("table", "chair", "shelf", "cabinet", "bed", "sofa", "lamp", "block")


@dataclass
class RoomsOptions:
    """Options of the rooms family."""

    ceiling: bool = True  # close the room with a ceiling (lit by lights below it)
    fovy: float = 70.0  # vertical field of view, degrees (ScanNet-like wide angle)

    def __post_init__(self):
        if not isinstance(self.ceiling, bool):
            raise ValueError(f"ceiling={self.ceiling!r} must be a bool (True or False)")
        if not (isinstance(self.fovy, (int, float)) and 20 <= self.fovy <= 120):
            raise ValueError(f"fovy={self.fovy!r} is out of range; allowed: [20, 120] degrees")


def _furniture(b: SceneBuilder, rng, kind: str, x: float, y: float, yaw: float) -> float:
    """Add one furniture compound at (x, y) rotated by yaw; returns the height of a top that
    small objects can stand on (0 if it has none)."""
    c, s = math.cos(yaw), math.sin(yaw)

    def put(cls, type_, size, local):  # local offset in the furniture frame
        lx, ly, lz = local
        b.geom(cls, type_, size, [x + c * lx - s * ly, y + s * lx + c * ly, lz], mat, euler=(0, 0, yaw))

    mat = b.material(rng, repeat=rng.uniform(1, 4))
    if kind == "table":
        w, d, h = rng.uniform(0.4, 0.9), rng.uniform(0.3, 0.6), rng.uniform(0.65, 0.8)
        put("table", "box", [w, d, 0.025], [0, 0, h])
        for sx in (-1, 1):
            for sy in (-1, 1):
                put("table", "box", [0.03, 0.03, h / 2], [sx * (w - 0.05), sy * (d - 0.05), h / 2])
        return h + 0.025
    if kind == "chair":
        w, h = rng.uniform(0.2, 0.28), rng.uniform(0.42, 0.5)
        put("chair", "box", [w, w, 0.03], [0, 0, h])
        put("chair", "box", [w, 0.03, 0.25], [0, w - 0.03, h + 0.25])
        for sx in (-1, 1):
            for sy in (-1, 1):
                put("chair", "cylinder", [0.02, h / 2], [sx * (w - 0.04), sy * (w - 0.04), h / 2])
        return 0.0
    if kind == "shelf":
        w, d, h = rng.uniform(0.3, 0.6), rng.uniform(0.15, 0.25), rng.uniform(1.2, 2.0)
        for sx in (-1, 1):
            put("shelf", "box", [0.02, d, h / 2], [sx * w, 0, h / 2])
        for k in range(int(rng.integers(3, 6))):
            put("shelf", "box", [w, d, 0.015], [0, 0, 0.05 + k * (h - 0.1) / 4])
        return 0.0
    if kind == "cabinet":
        w, d, h = rng.uniform(0.3, 0.7), rng.uniform(0.2, 0.35), rng.uniform(0.6, 1.1)
        put("cabinet", "box", [w, d, h / 2], [0, 0, h / 2])
        return h
    if kind == "bed":
        w, d = rng.uniform(0.7, 1.0), rng.uniform(0.45, 0.8)
        put("bed", "box", [w, d, 0.22], [0, 0, 0.22])
        put("bed", "box", [0.05, d, 0.45], [-w + 0.05, 0, 0.45])
        return 0.0
    if kind == "sofa":
        w, d = rng.uniform(0.6, 1.1), rng.uniform(0.35, 0.45)
        put("sofa", "box", [w, d, 0.2], [0, 0, 0.2])
        put("sofa", "box", [w, 0.1, 0.4], [0, d - 0.1, 0.4])
        for sx in (-1, 1):
            put("sofa", "box", [0.1, d, 0.3], [sx * (w - 0.1), 0, 0.3])
        return 0.0
    if kind == "lamp":
        h = rng.uniform(1.2, 1.7)
        put("lamp", "cylinder", [0.15, 0.02], [0, 0, 0.02])
        put("lamp", "cylinder", [0.015, h / 2], [0, 0, h / 2])
        put("lamp", "cylinder", [rng.uniform(0.12, 0.2), 0.12], [0, 0, h])
        return 0.0
    s_ = rng.uniform(0.15, 0.4, 3)  # a big box on the floor
    put("block", "box", s_, [0, 0, s_[2]])
    return 0.0


def make_scene(rng: np.random.Generator, frames: int, opts: RoomsOptions) -> Scene:
    W, D, Hh = rng.uniform(3.5, 9.0), rng.uniform(3.0, 7.0), rng.uniform(2.4, 3.2)
    b = SceneBuilder(fovy=opts.fovy, extent=max(W, D), znear=0.02 / max(W, D), zfar=4.0,
                     headlight=rng.uniform(0.45, 0.7))
    b.geom("floor", "plane", [W / 2, D / 2, 0.05], [0, 0, 0], b.material(rng, repeat=rng.uniform(0.5, 3)))
    wall = b.material(rng, repeat=rng.uniform(0.3, 2), mark_prob=0.3)
    for sx in (-1, 1):  # walls: boxes with their inner face on the room boundary
        b.geom("wall", "box", [0.05, D / 2 + 0.1, Hh / 2], [sx * (W / 2 + 0.05), 0, Hh / 2], wall)
    for sy in (-1, 1):
        b.geom("wall", "box", [W / 2 + 0.1, 0.05, Hh / 2], [0, sy * (D / 2 + 0.05), Hh / 2],
               wall if rng.random() < 0.6 else b.material(rng))
    if opts.ceiling:
        b.geom("ceiling", "box", [W / 2 + 0.1, D / 2 + 0.1, 0.05], [0, 0, Hh + 0.05],
               b.material(rng, builtin="flat", mark_prob=0.0))
    for _ in range(int(rng.integers(1, 4))):
        b.light([rng.uniform(-W / 3, W / 3), rng.uniform(-D / 3, D / 3), Hh - 0.1],
                diffuse=rng.uniform(0.35, 0.6))

    # Furniture stands in the band along the walls (centre 0.45–0.9 m from the wall, at most
    # ~0.8 m deep); the camera loop keeps 1.7 m from the walls (less in small rooms, where it
    # shrinks to the middle), so the camera never enters furniture.
    rx, ry = max(0.1, min(0.22 * W, W / 2 - 1.7)), max(0.1, min(0.22 * D, D / 2 - 1.7))
    placed: list[tuple[float, float]] = []
    n_target = int(rng.integers(4, 11))
    for _ in range(80):
        if len(placed) >= n_target:
            break
        kind = FURNITURE[int(rng.integers(len(FURNITURE)))]
        side = int(rng.integers(4))
        yaw = [0.5 * math.pi, -0.5 * math.pi, math.pi, 0.0][side] + rng.normal(0, 0.1)
        along = rng.uniform(-0.42, 0.42)
        margin = rng.uniform(0.45, 0.9)
        x, y = [(-W / 2 + margin, along * D), (W / 2 - margin, along * D),
                (along * W, -D / 2 + margin), (along * W, D / 2 - margin)][side]
        if any(abs(x - px) < 1.1 and abs(y - py) < 1.1 for px, py in placed):
            continue
        top = _furniture(b, rng, kind, x, y, yaw)
        for _ in range(int(rng.integers(0, 4)) if top > 0 else 0):  # clutter on tables/cabinets
            add_prop(b, rng, PROPS[int(rng.integers(len(PROPS)))], x + rng.uniform(-0.15, 0.15),
                     y + rng.uniform(-0.15, 0.15), top, scale=rng.uniform(1.0, 2.0))
        placed.append((x, y))
    for _ in range(int(rng.integers(1, 6))):  # doors, pictures, windows: flat panels on the walls
        side = int(rng.integers(4))
        pw, ph = rng.uniform(0.3, 0.9), rng.uniform(0.3, 1.0)
        pz = rng.uniform(ph + 0.05, Hh - ph - 0.05) if Hh - 2 * ph > 0.1 else Hh / 2
        a = rng.uniform(-0.4, 0.4)
        pos, size = [([-W / 2 + 0.01, a * D, pz], [0.01, pw, ph]), ([W / 2 - 0.01, a * D, pz], [0.01, pw, ph]),
                     ([a * W, -D / 2 + 0.01, pz], [pw, 0.01, ph]), ([a * W, D / 2 - 0.01, pz], [pw, 0.01, ph])][side]
        b.geom("wall", "box", size, pos, b.material(rng, mark_prob=0.6))

    t = np.linspace(0.0, 2 * math.pi, frames, endpoint=False) + rng.uniform(0, 2 * math.pi)
    direction = 1 if rng.random() < 0.5 else -1
    pos = np.stack([rx * np.cos(direction * t * 0.6), ry * np.sin(direction * t * 0.6),
                    rng.uniform(1.1, 1.8) + 0.1 * smooth_noise(rng, frames)], axis=-1)
    yaw = rng.uniform(0, 2 * math.pi) + direction * np.radians(rng.uniform(120, 300)) * np.linspace(0, 1, frames)
    yaw += 0.3 * smooth_noise(rng, frames)
    pitch = np.radians(rng.uniform(-25, 0) + 8 * smooth_noise(rng, frames))
    fwd = np.stack([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)], axis=-1)
    cams = np.stack([look_at(p, p + f) for p, f in zip(pos, fwd)])  # [T, 4, 4]
    model, data, table = b.compile()
    return Scene(model, data, table, cams, opts.fovy,
                 meta={"room_size": [round(float(v), 3) for v in (W, D, Hh)], "furniture": len(placed),
                       "ceiling": opts.ceiling})
