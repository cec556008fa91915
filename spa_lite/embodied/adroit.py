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

Experts: CortexBench's demonstrations (probably DAPG policies') cannot be downloaded.
  * **relocate**: a scripted, privileged expert (:class:`RelocateExpert`): the grasp site ``S_grasp`` is
    driven onto the ball by damped-least-squares IK on the arm's 3 slides and 3 rotations, the fingers and
    thumb close, the ball is lifted 10 cm and carried to the target; joint targets become controls through
    the actuators' own gain / bias with gravity feed-forward. Measured over 50 episodes: success 44 / 50
    (goal held 39–81 steps in the successes). Demos keep only successful episodes (stated in each set).
  * **pen**: none yet. Sampling MPC with the simulator as its model (MPPI, 32–64 samples, horizon 6–10,
    noise 0.1–0.5) reached the goal on more than 20 steps in 1 of 11 episodes (it drops the pen at high
    noise and cannot turn it far at low noise); a scripted in-hand rotation was not attempted. Asking for
    pen fails at once, saying so.
"""
from __future__ import annotations

import hashlib
import inspect
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from spa_lite.embodied.demos import load_episode_arrays, save_episode_arrays
from spa_lite.embodied.envs import FastFrames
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


class AdroitEnv(FastFrames):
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

    def render(self, size: int = 64) -> np.ndarray:
        """``vil_camera`` of the current state as uint8 [size, size, 3], row 0 = top."""
        return self._frame(self.model, self.data, CAMERA, size)


# ----------------------------------------------------------------------------- experts

EXPERT_TASKS = ("relocate",)  # the tasks with an expert (pen: none yet, see the module docstring)
NO_EXPERT = {"pen": "no pen expert yet: sampling MPC reached the goal in 1 of 11 episodes and no scripted in-hand "
                    "rotation exists (spa_lite.embodied.adroit's docstring)"}


@dataclass(frozen=True)
class RelocateScript:
    """The relocate expert's settings (part of its id: another setting is another expert)."""

    close: float = 1.2  # flexion (rad) of the four fingers' J2, J1, J0
    thumb: tuple = (0.6, 1.1, 0.1, 0.3, -0.6)  # THJ4 .. THJ0 when closed
    approach: float = 0.07  # m above the ball before the descent
    lift: float = 0.10  # m lifted before the carry
    close_steps: int = 8  # steps over which the hand closes
    hold_steps: int = 14  # steps from the start of the closure to the lift
    lift_steps: int = 10  # steps of the lift before the carry
    ik_iters: int = 40


class RelocateExpert:
    """Scripted relocate: approach above the ball, descend until ``S_grasp`` is at its centre, close, lift, carry.

    Privileged (reads the simulator: ball, target, grasp site, bias forces); deterministic; one instance per
    env, :meth:`reset` at each episode start. ``expert()`` → the normalised action in [-1, 1] for this step.
    """

    def __init__(self, env: AdroitEnv, script: RelocateScript = RelocateScript()) -> None:
        import mujoco

        if env.task.name != "relocate":
            raise ValueError(f"RelocateExpert needs the relocate env, got task={env.task.name!r}")
        self.env, self.s = env, script
        m = env.model
        self._mj = mujoco
        self._scratch = mujoco.MjData(m)
        self._site = env._env.S_grasp_site_id
        self._lo, self._hi = m.actuator_ctrlrange[:, 0].copy(), m.actuator_ctrlrange[:, 1].copy()
        self._gain, self._kb = m.actuator_gainprm[:, 0].copy(), -m.actuator_biasprm[:, 1].copy()
        self._jlo, self._jhi = m.jnt_range[:6, 0].copy(), m.jnt_range[:6, 1].copy()
        names = [m.joint(j).name for j in range(m.nu)]
        self._closed = np.zeros(m.nu)
        thumb = dict(zip(("THJ4", "THJ3", "THJ2", "THJ1", "THJ0"), script.thumb))
        for i, n in enumerate(names):
            if n[:2] in ("FF", "MF", "RF", "LF") and n[2:] in ("J2", "J1", "J0"):
                self._closed[i] = script.close
            elif n in thumb:
                self._closed[i] = thumb[n]
        self.reset()

    def reset(self) -> None:
        self.phase, self._t_phase, self._q_arm = 0, 0, np.zeros(6)

    def _ik(self, target: np.ndarray) -> np.ndarray:
        mj, m, d, sd = self._mj, self.env.model, self.env.data, self._scratch
        q = self._q_arm.copy()
        jac = np.zeros((3, m.nv))
        for _ in range(self.s.ik_iters):
            sd.qpos[:] = d.qpos
            sd.qpos[:6] = q
            mj.mj_kinematics(m, sd)
            mj.mj_comPos(m, sd)
            err = target - sd.site_xpos[self._site]
            if np.linalg.norm(err) < 5e-4:
                break
            mj.mj_jacSite(m, sd, jac, None, self._site)
            j = jac[:, :6]
            q = np.clip(q + j.T @ np.linalg.solve(j @ j.T + 1e-4 * np.eye(3), err), self._jlo, self._jhi)
        self._q_arm = q
        return q

    def __call__(self) -> np.ndarray:
        s, env, d = self.s, self.env, self.env.data
        t = env.t
        ball = d.xpos[env._env.obj_body_id].copy()
        goal = d.site_xpos[env._env.target_obj_site_id].copy()
        grasp = d.site_xpos[self._site]
        fingers = np.zeros_like(self._closed)
        if self.phase == 0:  # above the ball
            target = ball + [0.0, 0.0, s.approach]
            if np.linalg.norm(grasp - target) < 0.02 or t > 50:
                self.phase = 1
        if self.phase == 1:  # down onto it
            target = ball
            if np.linalg.norm(grasp - target) < 0.01 or t > 80:
                self.phase, self._t_phase = 2, t
        if self.phase == 2:  # close
            target = ball
            fingers = self._closed * min(1.0, (t - self._t_phase) / s.close_steps)
            if t - self._t_phase > s.hold_steps:
                self.phase, self._t_phase = 3, t
        if self.phase == 3:  # lift
            target, fingers = ball + [0.0, 0.0, s.lift], self._closed
            if t - self._t_phase > s.lift_steps:
                self.phase = 4
        if self.phase == 4:  # carry to the target and hold it there
            target, fingers = goal, self._closed
        q = fingers.copy()
        q[:6] = self._ik(target)
        ctrl = np.clip((self._kb * q + d.qfrc_bias[: len(q)]) / self._gain, self._lo, self._hi)
        return ((ctrl - env._env.act_mean) / env._env.act_rng).astype(np.float32)


def expert_id(task) -> str:
    """12 hex digits naming a task's expert (its source and settings): part of every demo cache key."""
    t = resolve_adroit_task(task)
    if t.name not in EXPERT_TASKS:
        raise ValueError(f"task={t.name!r}: {NO_EXPERT[t.name]}; tasks with an expert: {list(EXPERT_TASKS)}")
    src = inspect.getsource(RelocateExpert) + repr(asdict(RelocateScript()))
    return hashlib.sha1(src.encode()).hexdigest()[:12]


def make_expert(env: AdroitEnv):
    expert_id(env.task)  # refuses a task without an expert
    return RelocateExpert(env)


DEMO_SEED_BASE = 1_000_000  # as the other suites: demo k of seed s uses episode seed 1e6 + 1e4·s + k
PAPER_TASK_NAMES = {"relocate": "Relocate", "pen": "Pen"}  # data/paper/appx_vc1.csv (suite AD)


def run_expert_episode(env: AdroitEnv, episode_seed: int, size: int | None = 64, expert=None) -> dict:
    """One expert episode: ``actions`` [T, A], ``state`` [T, S] (the observation before each action), ``frames``
    (uint8 [T, size, size, 3]) unless ``size`` is None, ``goal_steps``, ``success`` (the >N-steps rule),
    ``return`` and ``episode_seed``. Rendering does not touch the physics."""
    s = env.reset(int(episode_seed))
    expert = make_expert(env) if expert is None else expert
    expert.reset()
    frames, acts, states, ret, done = [], [], [], 0.0, False
    while not done:
        if size is not None:
            frames.append(env.render(size))
        a = expert()
        states.append(s)
        acts.append(a)
        s, r, done, _ = env.step(a)
        ret += r
    out = {"actions": np.stack(acts), "state": np.stack(states), "goal_steps": int(env.goal_steps),
           "success": bool(env.success()), "return": float(ret), "episode_seed": int(episode_seed)}
    if size is not None:
        out["frames"] = np.stack(frames)
    return out


def demo_cache_path(root, task: str, size: int | None, n: int, seed: int, expert: str, keep: str = "success") -> Path:
    what = f"{CAMERA}-{size}px" if size is not None else "state"
    return Path(root) / f"adroit-v1-{task}-{what}-h{ADROIT_TASKS[task].horizon}-n{n}-s{seed}-{keep}-x{expert}.npz"


def collect_demos(task, n: int = 100, size: int | None = 64, seed: int = 0, root=None, keep: str = "success",
                  max_attempts_factor: int = 3, progress: bool = True) -> list[dict]:
    """``n`` expert demonstrations of ``task`` rendered from ``vil_camera`` at ``size`` px (``None``: no frames, the
    state ceiling's; the same episodes). ``keep="success"`` (default) keeps only episodes that meet the success
    rule, trying up to ``max_attempts_factor · n`` episode seeds (demo k is episode seed 1e6 + 1e4·seed + k,
    failed attempts included); ``keep="all"`` keeps every episode. Cached as one ``.npz`` under ``root``
    (atomic), keyed by the task, size, count, seed, filter and the expert's id."""
    from spa_lite.utils.progress import progress as tqdm
    from spa_lite.utils.validate import check_choice

    t = resolve_adroit_task(task)
    xid = expert_id(t)
    check_range("n", n, 1, integer=True)
    if size is not None:
        check_range("size", size, 8, 1024, integer=True)
    check_range("seed", seed, 0, integer=True)
    check_choice("keep", keep, ("success", "all"))
    check_range("max_attempts_factor", max_attempts_factor, 1, integer=True)
    path = demo_cache_path(root, t.name, size, n, seed, xid, keep) if root is not None else None
    if path is not None and path.exists():
        return _load_demos(path)
    demos, attempts = [], n if keep == "all" else n * max_attempts_factor
    with AdroitEnv(t) as env:
        expert = make_expert(env)
        bar = tqdm(total=n, desc=f"demos adroit {t.name} {f'{size}px' if size else 'state'}", disable=not progress,
                   leave=False)
        for k in range(attempts):
            if len(demos) >= n:
                break
            ep = run_expert_episode(env, DEMO_SEED_BASE + 10_000 * seed + k, size, expert)
            if keep == "all" or ep["success"]:
                demos.append(ep)
                bar.update(1)
        bar.close()
    if len(demos) < n:
        raise RuntimeError(f"the {t.name} expert succeeded in only {len(demos)} of {attempts} episodes; n={n} "
                           f"not reached")
    if path is not None:
        _save_demos(path, demos)
    return demos


def demo_stats(demos: list[dict]) -> dict:
    g = np.array([d["goal_steps"] for d in demos])
    return {"n": int(len(g)), "success": float(np.mean([d["success"] for d in demos])),
            "goal_steps_mean": float(g.mean()), "goal_steps_min": int(g.min()),
            "seeds": [int(d["episode_seed"]) for d in demos][:3] + ["..."]}


_DEMO_STEPS = ("frames", "actions", "state")  # per-step arrays of a cached demo set
_DEMO_SCALARS = {"episode_seed": int, "return": float, "goal_steps": int, "success": bool}  # one value per episode


def _save_demos(path: Path, demos: list[dict]) -> None:
    save_episode_arrays(path, demos, _DEMO_STEPS, _DEMO_SCALARS)


def _load_demos(path: Path) -> list[dict]:
    return load_episode_arrays(path, _DEMO_STEPS, _DEMO_SCALARS)


__all__ = ["ADROIT_TASKS", "AdroitTask", "AdroitEnv", "resolve_adroit_task", "episode_success", "CAMERA",
           "PEN_DROP_Z", "EXPERT_TASKS", "RelocateScript", "RelocateExpert", "expert_id", "make_expert",
           "run_expert_episode", "collect_demos", "demo_cache_path", "demo_stats", "DEMO_SEED_BASE", "PAPER_TASK_NAMES"]
