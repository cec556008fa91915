"""``metaworld``: the real Meta-World Sawyer scenes (MuJoCo assets), seen from free viewpoints.

Each scene is one MT1 task environment (a random task from ``tasks``) set to one of its
50 MT1 variants (which place the task objects and goal), reset, after which the arm is
moved by 0–40 random actions so that its pose varies too. Environments are cached per
task within a build and closed by :func:`release` at its end. The frame is Meta-World's world frame:
table top at z = 0, centre (0, 0.6, 0), the robot base near the origin, floor at
z ≈ -0.91. Cameras sweep an arc around a look-at point on the table (distance 0.8–1.6 m,
elevation 20–65°, 60–140° of azimuth; directly behind the robot is avoided).

The pose is exact: the model's world-attached ``topview`` camera is re-used and its
``cam_xpos`` / ``cam_xmat`` are overwritten per frame (``ipd = 0``), which sidesteps the
free-camera stereo-eye offset described in shared/notes/simulators.md.
Classes: floor, table (``tablelink``), wall (the table's retaining wall), robot (the
Sawyer: every body under ``base`` plus the mocap), task_object (everything else).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from spa_lite.data.cameras import look_at, smooth_noise, spherical_eye
from spa_lite.data.classes import CLASS_IDS
from spa_lite.data.scene import Scene

DEFAULT_TASKS = ("drawer-open-v3", "button-press-topdown-v3", "bin-picking-v3", "hammer-v3",
                 "assembly-v3", "door-open-v3", "pick-place-v3", "window-open-v3")


@dataclass
class MetaworldOptions:
    """Options of the metaworld family."""

    tasks: tuple = DEFAULT_TASKS  # MT1 task names (metaworld 3.1.1, "-v3") scenes draw from
    fovy: float = 50.0  # vertical field of view, degrees

    def __post_init__(self):
        if isinstance(self.tasks, str):
            self.tasks = tuple(t for t in self.tasks.split(",") if t)
        self.tasks = tuple(self.tasks)
        if not self.tasks:
            raise ValueError("tasks=() is empty; allowed: one or more Meta-World MT1 task names")
        from metaworld.policies import ENV_POLICY_MAP  # the 50 MT50 task names

        bad = [t for t in self.tasks if t not in ENV_POLICY_MAP]
        if bad:
            raise ValueError(f"tasks={bad!r} are not Meta-World tasks; allowed: {sorted(ENV_POLICY_MAP)}")
        if not (isinstance(self.fovy, (int, float)) and 20 <= self.fovy <= 120):
            raise ValueError(f"fovy={self.fovy!r} is out of range; allowed: [20, 120] degrees")


def geom_classes(model) -> np.ndarray:
    """Class id per geom of a Meta-World model, from the body tree."""
    names = [model.body(i).name for i in range(model.nbody)]
    robot_root = names.index("base") if "base" in names else -1
    table = np.zeros(model.ngeom, dtype=np.int64)
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        chain = [b]
        while chain[-1] != 0:
            chain.append(int(model.body_parentid[chain[-1]]))
        if b == 0:
            cls = "floor"
        elif names[b] == "tablelink":
            cls = "table"
        elif names[b] == "RetainingWall":
            cls = "wall"
        elif robot_root in chain or names[b] == "mocap":
            cls = "robot"
        else:
            cls = "task_object"
        table[g] = CLASS_IDS[cls]
    return table


_ENVS: dict[str, object] = {}  # task -> env, re-used across scenes (gym.make costs ~2 s)


def release() -> None:
    """Close the cached environments (called at the end of every build)."""
    while _ENVS:
        _ENVS.popitem()[1].close()


def _env(task: str):
    import gymnasium as gym
    import metaworld  # noqa: F401  (registers the Meta-World/* environments)

    if task not in _ENVS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _ENVS[task] = gym.make("Meta-World/MT1", env_name=task, seed=0)
    return _ENVS[task]


def make_scene(rng: np.random.Generator, frames: int, opts: MetaworldOptions) -> Scene:
    import mujoco

    task = opts.tasks[int(rng.integers(len(opts.tasks)))]
    env = _env(task)
    # Pick the MT1 variant (object / goal placement) ourselves and reset the raw env, so a
    # scene does not depend on what the cached env did before (the task-sampling wrapper's
    # RNG would carry history; SawyerXYZEnv.reset ignores its seed argument).
    tasks = env.get_wrapper_attr("tasks")
    variant = int(rng.integers(len(tasks)))
    u = env.unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u.set_task(tasks[variant])
        u.reset()
        n_steps = int(rng.integers(0, 41))
        for _ in range(n_steps):
            u.step(rng.uniform(-1, 1, 4).astype(np.float32))
    model, data = u.model, u.data
    mujoco.mj_forward(model, data)

    base_az = rng.uniform(math.radians(-40), math.radians(220))  # avoid behind the robot (-90°)
    sweep = math.radians(rng.uniform(60, 140))
    s = np.linspace(-0.5, 0.5, frames)
    az = base_az + sweep * s + 0.1 * smooth_noise(rng, frames)
    el = np.radians(rng.uniform(30, 55) + 10 * smooth_noise(rng, frames))
    dist = rng.uniform(1.0, 1.4) + 0.2 * smooth_noise(rng, frames)
    look = np.array([rng.uniform(-0.15, 0.15), rng.uniform(0.5, 0.75), rng.uniform(0.02, 0.12)])
    jitter = 0.05 * np.stack([smooth_noise(rng, frames) for _ in range(3)], axis=-1)
    cams = np.stack([look_at(spherical_eye(look, d, a, e), look + j)
                     for d, a, e, j in zip(dist, az, el, jitter)])  # [T, 4, 4]
    return Scene(model, data, geom_classes(model), cams, opts.fovy, camera="topview",
                 meta={"task": task, "variant": variant, "random_steps": n_steps}, persistent=True)
