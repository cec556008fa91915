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
  * **relocate, since 2026-12-24**: a **DAgger student** (:class:`RelocateStudent`; ``python -m
    spa_lite.embodied.experts distill``, :mod:`spa_lite.embodied.distill`), an MLP of the 39-D observation in the
    SAC actors' layout distilled from the script below, shipped under ``data/experts/adroit/relocate/``: **46 of
    50** evaluation starts (the script 44 of the same 50), 16 rounds, 0.24 CPU h. Its demos are its own episodes
    without noise (:attr:`StudentSettings.dart` = 0), successful ones kept. Without the shipped actor, relocate
    falls back to the script (and its DART demos), as before.
  * **relocate's script** (the student's teacher): a scripted, privileged, **Markov** expert (:class:`RelocateExpert`): its action is a pure,
    smooth function of the 39-D observation (the state ceiling's own input; no phase, timer or IK memory).
    Forward kinematics of the observed joints gives the grasp site ``S_grasp`` and so the ball and the target;
    the arm aims 7 cm above the ball and descends as it comes over it, the fingers and thumb close as the grasp
    site reaches it (closing fingers go on closing: the latch is their own closure), and as the closure
    completes the ball is lifted 10 cm and carried to the target; damped-least-squares IK on the arm's 3 slides
    and 3 rotations warm-started at the current joints, gravity feed-forward through the actuators' own gain /
    bias. Measured over demo seeds 1e6 + k, k < 50, without noise: success 44 / 50 (goal held 30–96 steps in
    the successes). Demos are **DART** demos (:attr:`RelocateScript.dart`): the env executes the expert's action
    plus Gaussian noise σ = 0.05 on the normalised action (seeded by the episode seed), the clean action of the
    visited state is the label, and only successful episodes are kept (100 of 276 noisy episodes; the σ, the
    attempts and the kept fraction are in each demo set's summary, the σ in the expert's id and the cache name).
    BC state ceiling (``adroit_eval --encoders --budget default --demos 100``: VC-1 BC, 100 demos, 3 seeds x 10
    episodes, last epoch): **36.7 %** (seeds 100 / 200 / 300: 20 / 20 / 70 %). History, same BC, quick checks
    on 10 episodes of seed 100 unless said: the earlier *timed* script (phase switches on elapsed steps, IK
    warm-started from its own last solution; 43–44 / 50 alone) gave 1 / 10 (25 demos) and 0 / 10 (100 demos;
    both as reported before this rewrite);
    this Markov script without noise 3 / 10 (25 demos), 0 / 10 (100 demos); with DART σ = 0.03 4 / 10 and
    4 / 10 (100 demos, seeds 100, 200; 61 % of noisy episodes succeed); σ = 0.05 5 / 10 (100 demos);
    σ = 0.1 4 / 10 (100 demos, but only 4 % of noisy episodes succeed). The ceiling is non-trivial but well
    below the expert's 88 % and varies much with the training seed; the learner's failures were not diagnosed
    (the noisy expert's own failures are mostly late grasps and balls dropped in the lift).
  * **pen**: a state-based **SAC** expert (:class:`PenExpert`; ``python -m spa_lite.embodied.experts train --suite
    adroit --task pen --steps 1000000``, stable-baselines3 with the DMC experts' settings, seed 0, 1M policy
    steps, 2.2 CPU h), shipped under ``data/experts/adroit/pen/``: **56 % of 50 evaluation starts** meet the rule
    (drops 10 %; the first expert, 350k steps of another run: 36 %, drops 36 %; zero action 2 / 50, uniform random
    0 / 50). It trains on v1's dense reward with v1's time structure (a drop
    costs −5 a step, the episode goes on): v0's early end at the drop rewarded dropping the pen, whose per-step
    reward (orientation similarity − distance) is negative for targets that point away from the start, and a
    first run dropped more pens as it trained. Success appeared late (0 % on the curve's 5 starts up to 275k
    steps, 20 → 35 % on 20 starts from 275k to 350k; seed 1 was at 10 % of 20 starts at 125k when stopped);
    the longer run did better (46 % at 675k, 56 % at 1M), still below a solved pen, a finding, not hidden.
    **Its demos come from the actor plus a search in the simulator** (:attr:`PenSettings.lookahead`,
    :mod:`spa_lite.embodied.lookahead`: at each step 8 first actions — the actor's and 7 with σ 0.1 Gaussian
    noise — each rolled out 15 steps by the actor in the simulator, the best summed reward executed, a drop ranked
    last): **78 % of the same 50 starts** (39; 11 won and 0 lost against the actor alone, exact McNemar
    p = 0.001; drops 4 %; ``python -m spa_lite.embodied.experts lookahead --suite adroit --task pen``, the card's
    ``lookahead`` entry), 4.5 CPU s an episode. The demos are its successful episodes only, labelled with the
    action it executed (σ = 0, up to 10 × their number tried); an episode may end early when the pen drops after
    meeting the rule. Before it: sampling MPC with the simulator as its model and no actor (MPPI, 32–64 samples,
    horizon 6–10) met the rule in 1 of 11 episodes, and a greedy finite-difference controller (the gradient of
    orientation similarity over a 3-step look-ahead) dropped the pen in 6 of 6.
"""
from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from spa_lite.embodied.demos import load_episode_arrays, save_episode_arrays, source_text
from spa_lite.embodied.lookahead import Lookahead, LookaheadExpert, mujoco_restore, mujoco_snapshot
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

    def __init__(self, task, horizon: int | None = None, end_on_drop: bool | None = None) -> None:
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
        self.end_on_drop = self.task.drop_ends if end_on_drop is None else bool(end_on_drop)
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
        done = self.t >= self.horizon or (dropped and self.end_on_drop)
        if dropped:
            self._obs = self._obs.copy()
        return self._obs, float(reward), done, {"success": ok, "dropped": dropped, "goal_steps": self.goal_steps,
                                               "t": self.t}

    def state(self) -> np.ndarray:
        return self._obs

    def snapshot(self) -> tuple:
        """The simulator's full state and this env's counters, for :meth:`restore` (a lookahead expert's search)."""
        return mujoco_snapshot(self.model, self.data), self.t, self.goal_steps, self._obs

    def restore(self, snap: tuple) -> None:
        """Back to a :meth:`snapshot` exactly: the episode goes on as if nothing had run since."""
        sim, self.t, self.goal_steps, self._obs = snap
        mujoco_restore(self.model, self.data, sim)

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

def _pen_actor_path(out=None) -> Path:
    from spa_lite.embodied.expert_actor import actor_path

    return actor_path("adroit", "pen", out)


def expert_tasks() -> tuple[str, ...]:
    """The Adroit tasks with an expert: relocate (scripted) and pen once its SAC expert is shipped."""
    return ("relocate", "pen") if _pen_actor_path().exists() else ("relocate",)


EXPERT_TASKS = expert_tasks()  # at import (the paper's order)
NO_EXPERT = {"pen": "no pen expert shipped (data/experts/adroit/pen/actor.pt is missing; train one: python -m "
                    "spa_lite.embodied.experts train --suite adroit --task pen)"}


@dataclass(frozen=True)
class PenSettings:
    """The pen expert's demo settings (part of its id)."""

    dart: float = 0.0  # DART σ on the normalised action executed in a demo (the label stays the clean action)
    lookahead: Lookahead | None = Lookahead()  # the actor plus a search in the simulator; None: the actor alone


class PenExpert:
    """The shipped SAC pen expert (:mod:`spa_lite.embodied.experts`, ``--suite adroit``): the deterministic actor
    of the 45-D observation — Markov, as the state ceiling's input. ``expert()`` → :meth:`act` of the env's
    current observation."""

    def __init__(self, env: AdroitEnv, settings: PenSettings = PenSettings(), out=None) -> None:
        from spa_lite.embodied.expert_actor import load_actor

        if env.task.name != "pen":
            raise ValueError(f"PenExpert needs the pen env, got task={env.task.name!r}")
        self.env, self.s = env, settings
        self.actor = load_actor("adroit", "pen", out)
        self.info: dict = {}
        self._plan = None if settings.lookahead is None else LookaheadExpert(env, self.actor, settings.lookahead)

    def reset(self, episode_seed: int = 0) -> None:
        """Seeds the lookahead's candidates (the actor alone has no state)."""
        if self._plan is not None:
            self._plan.reset(episode_seed)

    def act(self, obs) -> np.ndarray:
        return self.actor(obs) if self._plan is None else self._plan.act(obs)

    def __call__(self) -> np.ndarray:
        return self.act(self.env.state())


def expert_lookahead(task) -> Lookahead | None:
    """The search a task's demo expert runs around its actor (pen: :attr:`PenSettings.lookahead`), or None."""
    return PenSettings().lookahead if resolve_adroit_task(task).name == "pen" else None


def expert_dart(task) -> float:
    """The DART σ of a task's demos (pen: :attr:`PenSettings.dart`; relocate: :attr:`StudentSettings.dart` for the
    shipped DAgger student, else :attr:`RelocateScript.dart`)."""
    name = resolve_adroit_task(task).name
    if name == "pen":
        return PenSettings().dart
    return StudentSettings().dart if relocate_student_shipped() else RelocateScript().dart


def _relocate_actor_path(out=None) -> Path:
    from spa_lite.embodied.expert_actor import actor_path

    return actor_path("adroit", "relocate", out)


def relocate_student_shipped() -> bool:
    """Whether relocate's demos come from the shipped DAgger student (``data/experts/adroit/relocate/actor.pt``,
    :mod:`spa_lite.embodied.distill`) rather than the script it was distilled from."""
    return _relocate_actor_path().exists()


@dataclass(frozen=True)
class StudentSettings:
    """The relocate DAgger student's demo settings (part of its id)."""

    dart: float = 0.0  # DART σ on the normalised action executed in a demo (the label stays the clean action)


class RelocateStudent(PenExpert):
    """The shipped DAgger student of relocate (:func:`spa_lite.embodied.distill.distill`): an MLP of the 39-D
    observation in the SAC actors' layout, distilled from :class:`RelocateExpert` — Markov, and a function the
    state ceiling's own policy class can represent. Rolled out as pen's actor (:class:`PenExpert`)."""

    def __init__(self, env: AdroitEnv, settings: StudentSettings = StudentSettings(), out=None) -> None:
        from spa_lite.embodied.expert_actor import load_actor

        if env.task.name != "relocate":
            raise ValueError(f"RelocateStudent needs the relocate env, got task={env.task.name!r}")
        self.env, self.s = env, settings
        self.actor = load_actor("adroit", "relocate", out)
        self.info: dict = {}
        self._plan = None


@dataclass(frozen=True)
class RelocateScript:
    """The relocate expert's settings (part of its id: another setting is another expert).

    Every switch of the script is a smooth function of the observation (``_smooth`` ramps between the two
    distances or closures named), so the expert is Markov in the learner's own 39-D input."""

    close: float = 1.2  # flexion (rad) of the four fingers' J2, J1, J0 when closed
    thumb: tuple = (0.6, 1.1, 0.1, 0.3, -0.6)  # THJ4 .. THJ0 when closed
    approach: float = 0.07  # m above the ball while the hand is not over it
    align: tuple = (0.01, 0.05)  # horizontal grasp-ball distance (m): descend fully below / not at all above
    dip: float = 0.03  # m below the ball's centre the descent aims (pressing down past the fingertips' stall)
    close_xy: tuple = (0.02, 0.035)  # the fingers close fully within / not beyond this horizontal distance (m)
    close_z: tuple = (0.018, 0.03)  # ... and this height of the grasp site above the ball's centre (m)
    latch: tuple = (0.1, 0.4, 0.07)  # closing fingers go on closing: closure ramp (0.1→0.4) while within 0.07 m
    carry: tuple = (0.6, 0.85)  # closure (fraction of ``close``) over which the arm turns from the ball to the carry
    lift: float = 0.10  # m: the carry aims straight up until the ball is this high, then at the target
    ball_radius: float = 0.035  # the ball rests on the table at this height
    ik_iters: int = 40
    dart: float = 0.05  # DART: Gaussian σ on the normalised action *executed* in a demo (the label stays clean)


def _smooth(x):
    """0 → 1 smoothstep on [0, 1] (clipped outside)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _ramp(x, lo, hi):
    """1 at ``x <= lo``, 0 at ``x >= hi``, smooth between."""
    return _smooth((hi - x) / (hi - lo))


class RelocateExpert:
    """Scripted relocate, **Markov**: the action is a pure, smooth function of the 39-D observation.

    From the observation alone (arm + hand joints, grasp site − ball, grasp site − target): forward kinematics
    of the joints gives the grasp site ``S_grasp``, hence the ball and the target. The arm aims above the ball,
    descends as it comes over it (aiming ``dip`` below its centre), the fingers and thumb close as the grasp
    site reaches it (closing fingers go on closing while the ball is near: the latch is the fingers' own
    closure, no hidden phase), and as the closure completes the arm lifts the ball ``lift`` and carries it to
    the target. The arm's joint targets come from damped-least-squares IK on its 6 joints warm-started at the
    *current* joint angles; targets become controls through the actuators' gain / bias with gravity
    feed-forward (``qvel = 0``). No timers, no memory: :meth:`act` of the same observation is the same action
    in any env, whatever came before. ``expert()`` → :meth:`act` of the env's current observation.
    """

    def __init__(self, env: AdroitEnv, script: RelocateScript = RelocateScript()) -> None:
        import mujoco

        if env.task.name != "relocate":
            raise ValueError(f"RelocateExpert needs the relocate env, got task={env.task.name!r}")
        self.env, self.s = env, script
        m = env.model
        self._mj, self._m = mujoco, m
        self._scratch = mujoco.MjData(m)
        self._site = env._env.S_grasp_site_id
        self._lo, self._hi = m.actuator_ctrlrange[:, 0].copy(), m.actuator_ctrlrange[:, 1].copy()
        self._gain, self._kb = m.actuator_gainprm[:, 0].copy(), -m.actuator_biasprm[:, 1].copy()
        self._jlo, self._jhi = m.jnt_range[:6, 0].copy(), m.jnt_range[:6, 1].copy()
        self._act_mean, self._act_rng = env._env.act_mean.copy(), env._env.act_rng.copy()
        names = [m.joint(j).name for j in range(m.nu)]
        self._closed, self._flex = np.zeros(m.nu), np.zeros(m.nu, bool)
        thumb = dict(zip(("THJ4", "THJ3", "THJ2", "THJ1", "THJ0"), script.thumb))
        for i, n in enumerate(names):
            if n[:2] in ("FF", "MF", "RF", "LF") and n[2:] in ("J2", "J1", "J0"):
                self._closed[i], self._flex[i] = script.close, True
            elif n in thumb:
                self._closed[i] = thumb[n]
        self.info: dict = {}

    def reset(self, episode_seed: int = 0) -> None:
        """Nothing to reset (the expert has no state); kept for the episode loop."""

    def _ik(self, q_arm: np.ndarray, target: np.ndarray) -> np.ndarray:
        mj, m, sd = self._mj, self._m, self._scratch
        q = q_arm.copy()
        jac = np.zeros((3, m.nv))
        for _ in range(self.s.ik_iters):
            sd.qpos[:6] = q
            mj.mj_kinematics(m, sd)
            mj.mj_comPos(m, sd)
            err = target - sd.site_xpos[self._site]
            if np.linalg.norm(err) < 5e-4:
                break
            mj.mj_jacSite(m, sd, jac, None, self._site)
            j = jac[:, :6]
            q = np.clip(q + j.T @ np.linalg.solve(j @ j.T + 1e-4 * np.eye(3), err), self._jlo, self._jhi)
        return q

    def act(self, obs) -> np.ndarray:
        """The normalised action in [-1, 1] for the 39-D observation ``obs`` (a pure function of it)."""
        s, mj, m, sd = self.s, self._mj, self._m, self._scratch
        obs = np.asarray(obs, dtype=np.float64)
        q = obs[:30]
        sd.qpos[:] = 0.0
        sd.qpos[:30] = q
        sd.qvel[:] = 0.0
        mj.mj_forward(m, sd)  # the grasp site and the gravity bias at these joint angles
        grasp = sd.site_xpos[self._site].copy()
        bias = sd.qfrc_bias[: m.nu].copy()
        ball, goal = grasp - obs[30:33], grasp - obs[33:36]
        e = ball - grasp
        dxy, dz, dist = float(np.linalg.norm(e[:2])), float(-e[2]), float(np.linalg.norm(e))
        closure = float(np.mean(q[self._flex]) / s.close)
        height = float(ball[2] - s.ball_radius)
        grip = _ramp(dxy, *s.close_xy) * _ramp(dz, *s.close_z)
        grip = max(grip, _smooth((closure - s.latch[0]) / (s.latch[1] - s.latch[0])) * _ramp(dist, s.latch[2] - 0.02,
                                                                                           s.latch[2]))
        above = ball + [0.0, 0.0, s.approach * (1.0 - _ramp(dxy, *s.align)) - s.dip]
        up = _smooth(height / s.lift)
        carry = (1.0 - up) * (ball + [0.0, 0.0, s.lift]) + up * goal
        k = _smooth((closure - s.carry[0]) / (s.carry[1] - s.carry[0])) * grip
        target = (1.0 - k) * above + k * carry
        qt = self._closed * grip
        qt[:6] = self._ik(q[:6], target)
        ctrl = np.clip((self._kb * qt + bias) / self._gain, self._lo, self._hi)
        self.info = {"closure": closure, "height": height, "dist": dist, "grip": float(grip), "carry": float(k)}
        return ((ctrl - self._act_mean) / self._act_rng).astype(np.float32)

    def __call__(self) -> np.ndarray:
        return self.act(self.env.state())


def expert_id(task) -> str:
    """12 hex digits naming a task's expert (its source and settings): part of every demo cache key."""
    t = resolve_adroit_task(task)
    if t.name not in expert_tasks():
        raise ValueError(f"task={t.name!r}: {NO_EXPERT[t.name]}; tasks with an expert: {list(expert_tasks())}")
    if t.name == "pen":
        src = source_text(PenExpert, LookaheadExpert, run_expert_episode) + repr(asdict(PenSettings()))
        return hashlib.sha1(src.encode() + _pen_actor_path().read_bytes()).hexdigest()[:12]
    if relocate_student_shipped():
        src = source_text(PenExpert, RelocateStudent, run_expert_episode) + repr(asdict(StudentSettings()))
        return hashlib.sha1(src.encode() + _relocate_actor_path().read_bytes()).hexdigest()[:12]
    src = source_text(_smooth, _ramp, RelocateExpert, run_expert_episode)
    src += repr(asdict(RelocateScript()))
    return hashlib.sha1(src.encode()).hexdigest()[:12]


def make_expert(env: AdroitEnv):
    """The task's demo expert: pen's SAC actor; relocate's DAgger student where shipped, else its script."""
    expert_id(env.task)  # refuses a task without an expert
    if env.task.name == "pen":
        return PenExpert(env)
    return RelocateStudent(env) if relocate_student_shipped() else RelocateExpert(env)


DEMO_SEED_BASE = 1_000_000  # as the other suites: demo k of seed s uses episode seed 1e6 + 1e4·s + k
PAPER_TASK_NAMES = {"relocate": "Relocate", "pen": "Pen"}  # data/paper/appx_vc1.csv (suite AD)


def run_expert_episode(env: AdroitEnv, episode_seed: int, size: int | None = 64, expert=None) -> dict:
    """One expert episode: ``actions`` [T, A] (the expert's clean action at each step: the BC label),
    ``state`` [T, S] (the observation before each action), ``frames`` (uint8 [T, size, size, 3]) unless ``size``
    is None, ``goal_steps``, ``success`` (the >N-steps rule), ``return``, ``episode_seed`` and ``dart`` (σ).
    With ``dart`` > 0 (:attr:`RelocateScript.dart`, DART) the env executes the label plus Gaussian noise of that
    σ on the normalised action, drawn from the episode seed, so the demo visits (and labels) states off the
    clean path; an episode is still a pure function of its seed. Rendering does not touch the physics."""
    s = env.reset(int(episode_seed))
    expert = make_expert(env) if expert is None else expert
    expert.reset(episode_seed)
    sigma = float(expert.s.dart)
    rng = np.random.default_rng([int(episode_seed), 0xDA27])
    frames, acts, states, ret, done = [], [], [], 0.0, False
    while not done:
        if size is not None:
            frames.append(env.render(size))
        a = expert()
        states.append(s)
        acts.append(a)
        noise = rng.standard_normal(a.shape) * sigma if sigma > 0 else 0.0
        s, r, done, _ = env.step(a + noise)
        ret += r
    out = {"actions": np.stack(acts), "state": np.stack(states), "goal_steps": int(env.goal_steps),
           "success": bool(env.success()), "return": float(ret), "episode_seed": int(episode_seed), "dart": sigma}
    if size is not None:
        out["frames"] = np.stack(frames)
    return out


def demo_cache_path(root, task: str, size: int | None, n: int, seed: int, expert: str, keep: str = "success",
                    dart: float | None = None) -> Path:
    """The demo cache file; ``dart`` (default: the task's :func:`expert_dart`, also inside ``expert``) is named."""
    what = f"{CAMERA}-{size}px" if size is not None else "state"
    dart = expert_dart(task) if dart is None else float(dart)
    return Path(root) / (f"adroit-v1-{task}-{what}-h{ADROIT_TASKS[task].horizon}-n{n}-s{seed}-{keep}-x{expert}"
                         f"-dart{dart:g}.npz")


def collect_demos(task, n: int = 100, size: int | None = 64, seed: int = 0, root=None, keep: str = "success",
                  max_attempts_factor: int | None = None, progress: bool = True) -> list[dict]:
    """``n`` expert demonstrations of ``task`` rendered from ``vil_camera`` at ``size`` px (``None``: no frames, the
    state ceiling's; the same episodes). ``keep="success"`` (default) keeps only episodes that meet the success
    rule, trying up to ``max_attempts_factor · n`` episode seeds (demo k is episode seed 1e6 + 1e4·seed + k,
    failed attempts included; default factor 3, or 8 when the demos carry DART noise, which fails more
    episodes, or 10 for pen, whose expert succeeds in about a third of its starts); ``keep="all"`` keeps every episode. Each demo records its ``attempt`` (k) and ``dart`` σ, so
    :func:`demo_stats` reports the kept fraction. Cached as one ``.npz`` under ``root`` (atomic), keyed by the
    task, size, count, seed, filter, the expert's id and the DART σ."""
    from spa_lite.utils.progress import progress as tqdm
    from spa_lite.utils.validate import check_choice

    t = resolve_adroit_task(task)
    xid = expert_id(t)
    check_range("n", n, 1, integer=True)
    if size is not None:
        check_range("size", size, 8, 1024, integer=True)
    check_range("seed", seed, 0, integer=True)
    check_choice("keep", keep, ("success", "all"))
    dart = expert_dart(t)
    if max_attempts_factor is None:  # pen's SAC expert meets the rule in about a third of its starts
        max_attempts_factor = 10 if t.name == "pen" else 8 if dart > 0 else 3
    check_range("max_attempts_factor", max_attempts_factor, 1, integer=True)
    path = demo_cache_path(root, t.name, size, n, seed, xid, keep, dart) if root is not None else None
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
            ep["attempt"] = k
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
    """A demo set's summary: its size, success, goal steps, first seeds, the DART σ its episodes were run with
    (``dart``; 0 = the clean expert) and how many episode seeds were tried to keep them (``attempts``)."""
    g = np.array([d["goal_steps"] for d in demos])
    attempts = int(max(d.get("attempt", -1) for d in demos)) + 1
    return {"n": int(len(g)), "success": float(np.mean([d["success"] for d in demos])),
            "goal_steps_mean": float(g.mean()), "goal_steps_min": int(g.min()),
            "seeds": [int(d["episode_seed"]) for d in demos][:3] + ["..."],
            "dart": float(demos[0].get("dart", 0.0)), "attempts": attempts or None,
            "kept_fraction": (len(g) / attempts) if attempts else None}


_DEMO_STEPS = ("frames", "actions", "state")  # per-step arrays of a cached demo set
_DEMO_SCALARS = {"episode_seed": int, "return": float, "goal_steps": int, "success": bool, "dart": float,
                 "attempt": int}  # one value per episode


def _save_demos(path: Path, demos: list[dict]) -> None:
    save_episode_arrays(path, demos, _DEMO_STEPS, _DEMO_SCALARS)


def _load_demos(path: Path) -> list[dict]:
    return load_episode_arrays(path, _DEMO_STEPS, _DEMO_SCALARS)


source_text(PenExpert, LookaheadExpert, run_expert_episode)  # read now: the text of the code this process runs (expert ids)
source_text(_smooth, _ramp, RelocateExpert, run_expert_episode)

__all__ = ["ADROIT_TASKS", "AdroitTask", "AdroitEnv", "resolve_adroit_task", "episode_success", "CAMERA",
           "PEN_DROP_Z", "EXPERT_TASKS", "expert_tasks", "expert_dart", "expert_lookahead", "PenSettings", "PenExpert", "RelocateScript",
           "StudentSettings", "RelocateStudent", "relocate_student_shipped",
           "RelocateExpert", "expert_id", "make_expert",
           "run_expert_episode", "collect_demos", "demo_cache_path", "demo_stats", "DEMO_SEED_BASE", "PAPER_TASK_NAMES"]


def make_gym_env(task, seed: int = 0):
    """A gymnasium ``Env`` over :class:`AdroitEnv` for RL experts (stable-baselines3): the 45-D / 39-D float32
    state, ``Box(-1, 1)`` actions, v1's dense reward and v1's time structure: never ``terminated``,
    ``truncated`` at the protocol's horizon (pen 100). A dropped pen does **not** end a training episode (v1:
    −5 a step while it is down): v0's early end would reward dropping it, since pen's per-step reward
    (orientation similarity − distance) is negative for every target that points away from the start — a
    first SAC run with the early end dropped more pens as it trained (20 → 40 % at 25k → 50k steps). The
    evaluation env keeps v0's end (it changes no success: a dropped pen never meets the goal). Episode i of the
    adapter is seeded ``seed + i``; ``reset(seed=k)`` restarts the count at k. ``info['success']`` is the
    episode's CortexBench verdict so far (goal held on more than ``success_steps`` steps)."""
    from spa_lite.embodied.envs import seeded_gym_env

    return seeded_gym_env(AdroitEnv(task, end_on_drop=False), seed, lambda env: {"success": env.success()})
