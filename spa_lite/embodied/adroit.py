"""Adroit (pen, relocate) for the embodied evaluation: CortexBench's protocol on gymnasium-robotics' v1 envs.

CortexBench (facebookresearch/eai-vc ``cortexbench/mujoco_vc``, ``Adroit_BC_config.yaml``; sources in
``docs/notes/cortexbench_issue14.md`` §3) evaluates pen-v0 and relocate-v0 of ``mj_envs`` by behaviour
cloning from ``vil_camera`` (256² there; here the encoder's size) with proprioception (pen: the 24 hand
joint angles ``obs[:24]``; relocate: the 6 arm + 24 hand joints ``obs[:30]``), 100 demonstrations, 25
evaluation episodes, horizons 100 / 200; an episode succeeds when the goal holds on **more than** 20
(pen) / 25 (relocate) of its steps (``evaluate_success``).

This module is the environment side of that protocol on gymnasium-robotics 1.4.2's ``AdroitHandPen-v1``
/ ``AdroitHandRelocate-v1`` (the same DAPG models and goal tests; mujoco bindings, not mujoco-py):
  * ``vil_camera`` (the same pose as mj_envs': ``pos="0 -1.2 1.2"``, 45° about x), rendered upright (the
    mujoco-py frame CortexBench flips with ``img[::-1]`` comes out of ``mujoco.Renderer`` the right way up),
    with shadows, reflections and multisampling off, as every suite of the kit;
  * pen: v1's default horizon is 200 and v1 never ends an episode; v0's was 100 and it ended (``done``,
    which mjrl's rollout obeys) when the pen fell below z = 0.075. Both v0 behaviours are restored here
    (:attr:`AdroitTask.drop_ends`). Relocate: 200 steps, never done, as v0;
  * the per-step goal test is v1's ``info['success']`` (v0's ``goal_achieved``: pen within 0.075 of its
    goal position and orientation similarity > 0.95; relocate: ball within 0.1 of the target), counted
    per episode by :func:`episode_success`.

Not here yet: **experts**. CortexBench's demonstrations (probably DAPG policies') cannot be downloaded.
Measured on this machine (issue 14's notes): a scripted palm-down grasp for relocate (IK on the arm's
slides and rotations with gravity feed-forward, finger closure) never lifted the ball in 24 episodes
over 12 settings, and sampling MPC with the simulator as its model (MPPI, 32–64 samples, horizon 6–10)
reached the pen goal on at most 20 of 100 steps in 8 episodes, dropping the pen in most. So the Adroit
suite is refused by ``python -m spa_lite.embodied --suite adroit`` until experts exist.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spa_lite.embodied.envs import check_gl
from spa_lite.utils.validate import check_range

CAMERA = "vil_camera"  # CortexBench's camera for both tasks
PEN_DROP_Z = 0.075  # mj_envs pen-v0: done when the pen's z falls below this


@dataclass(frozen=True)
class AdroitTask:
    """One CortexBench Adroit task: the kit's name, mj_envs' id, gymnasium-robotics' id, the protocol's numbers."""

    name: str
    cortexbench: str  # mj_envs id in CortexBench's configs
    gym_id: str  # gymnasium-robotics 1.4.2 id
    horizon: int  # policy steps per episode (v0's max_episode_steps)
    success_steps: int  # success = the goal held on more than this many steps
    proprio_dim: int  # CortexBench's proprio: obs[:proprio_dim]
    drop_ends: bool  # the episode ends when the object falls (pen-v0)


ADROIT_TASKS: dict[str, AdroitTask] = {t.name: t for t in (
    AdroitTask("relocate", "relocate-v0", "AdroitHandRelocate-v1", 200, 25, 30, False),
    AdroitTask("pen", "pen-v0", "AdroitHandPen-v1", 100, 20, 24, True),
)}  # the paper's VC-1 table order (AD: Relocate, Pen)


def resolve_adroit_task(name) -> AdroitTask:
    """``"pen"``, ``"pen-v0"`` or ``"AdroitHandPen-v1"`` → :class:`AdroitTask`; anything else raises, listing them."""
    if isinstance(name, AdroitTask):
        return name
    for t in ADROIT_TASKS.values():
        if name in (t.name, t.cortexbench, t.gym_id):
            return t
    raise ValueError(f"task={name!r} is not an Adroit task; allowed: {list(ADROIT_TASKS)} "
                     f"(or {[t.cortexbench for t in ADROIT_TASKS.values()]})")


def episode_success(goal_steps: int, task) -> bool:
    """CortexBench's rule: the goal held on more than ``success_steps`` steps of the episode."""
    t = resolve_adroit_task(task)
    check_range("goal_steps", goal_steps, 0, t.horizon, integer=True)
    return int(goal_steps) > t.success_steps


class AdroitEnv:
    """One Adroit task: seeded reset, the protocol's horizon and end rule, ``vil_camera`` frames, proprio.

    ``reset(seed)`` → the full state observation (float32: 45 for pen, 39 for relocate; the experts' and
    the state ceiling's input). ``step(action)`` clips to [-1, 1] (v1's normalised joint targets) and returns
    (state, reward, done, info) with ``info['success']`` (this step's goal test), ``info['dropped']`` (pen)
    and ``info['goal_steps']`` (the count so far); ``done`` at the horizon or, for the pen, when it drops.
    ``proprio()`` is CortexBench's proprioception; ``render(size)`` is ``vil_camera`` as uint8 [size, size, 3],
    row 0 = top. An episode is a pure function of the seed and the actions.
    """

    def __init__(self, task, horizon: int | None = None) -> None:
        import gymnasium as gym
        import gymnasium_robotics

        self.task = resolve_adroit_task(task)
        self.horizon = self.task.horizon if horizon is None else check_range("horizon", horizon, 1, self.task.horizon,
                                                                                integer=True)
        gym.register_envs(gymnasium_robotics)
        self._env = gym.make(self.task.gym_id).unwrapped  # no TimeLimit / checker wrappers: the horizon is ours
        self.model, self.data = self._env.model, self._env.data
        self.action_dim = int(self._env.action_space.shape[0])
        self.state_dim = int(self._env.observation_space.shape[0])
        self._renderers: dict[int, object] = {}
        self._obs = None
        self.t = 0
        self.goal_steps = 0

    def reset(self, seed: int) -> np.ndarray:
        check_range("seed", seed, 0, integer=True)
        obs, _ = self._env.reset(seed=int(seed))
        self._obs = np.asarray(obs, dtype=np.float32)
        self.t, self.goal_steps = 0, 0
        return self._obs

    def _dropped(self) -> bool:
        return bool(self.task.drop_ends and self.data.xpos[self._env.obj_body_id][2] < PEN_DROP_Z)

    def step(self, action) -> tuple[np.ndarray, float, bool, dict]:
        if self._obs is None:
            raise RuntimeError("step() before reset(seed)")
        if self.t >= self.horizon:
            raise RuntimeError(f"the episode is over (horizon={self.horizon} steps); call reset(seed)")
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(self.action_dim), -1.0, 1.0)
        obs, reward, _, _, info = self._env.step(a)
        self._obs = np.asarray(obs, dtype=np.float32)
        self.t += 1
        ok = bool(info["success"])
        self.goal_steps += ok
        dropped = self._dropped()
        done = self.t >= self.horizon or dropped
        if dropped:
            self._obs = self._obs.copy()
        return self._obs, float(reward), done, {"success": ok, "dropped": dropped, "goal_steps": self.goal_steps,
                                               "t": self.t}

    def state(self) -> np.ndarray:
        return self._obs

    def proprio(self) -> np.ndarray:
        """CortexBench's proprioception: the hand (pen) or arm + hand (relocate) joint angles."""
        return self._obs[: self.task.proprio_dim]

    def success(self) -> bool:
        """The episode so far by CortexBench's rule (:func:`episode_success`)."""
        return self.goal_steps > self.task.success_steps

    def _renderer(self, size: int):
        import mujoco

        if size not in self._renderers:
            check_gl()
            self.model.vis.quality.offsamples = 0  # before the Renderer: no multisample buffer
            r = mujoco.Renderer(self.model, size, size)
            r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            self._renderers[size] = r
        return self._renderers[size]

    def render(self, size: int = 64) -> np.ndarray:
        """``vil_camera`` of the current state as uint8 [size, size, 3], row 0 = top."""
        check_range("size", size, 8, 1024, integer=True)
        r = self._renderer(size)
        r.update_scene(self.data, camera=CAMERA)
        return np.ascontiguousarray(r.render())

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:  # avoid EGL tracebacks at exit
        try:
            self.close()
        except Exception:
            pass


__all__ = ["ADROIT_TASKS", "AdroitTask", "AdroitEnv", "resolve_adroit_task", "episode_success", "CAMERA",
           "PEN_DROP_Z"]
