"""DeepMind Control for the embodied evaluation: CortexBench's five DMC tasks, camera 0, SAC experts.

VC-1's CortexBench (facebookresearch/eai-vc, ``cortexbench/mujoco_vc/visual_imitation``) evaluates a
frozen encoder on walker-stand, walker-walk, reacher-easy, cheetah-run and finger-spin by behaviour
cloning: camera id 0 at 256² (here: the encoder's size, 64 px by default), **no proprioception**, 100
expert demonstrations, history 3 fused as for Meta-World, BatchNorm MLP (256, 256, 256) ReLU, Adam
1e-3, batch 256, 100 epochs, 10 evaluation episodes with episode k seeded ``seed + k``, training
seeds 100 / 200 / 300; the score is the mean episode return ÷ 10 (0–100), the return being on
dm_control's 0–1000 scale (eai-vc issue #14). Facts and sources: ``docs/notes/cortexbench_issue14.md``.

Faithful: dm_control 1.0.28's suite tasks (the same MJCF models and rewards as the dmc2gym fork's),
camera id 0 (``side`` for walker / cheetah, the top-down ``fixed`` for reacher, ``cam0`` for finger),
no proprioception, the protocol's counts and seeds.

Choices (not verifiable):
  * **frame skip 2, 500 policy steps.** CortexBench's dmc2gym fork registers the envs with a frame
    skip and horizon that no stored copy shows (stock dmc2gym: ``frame_skip=1``, 1000 steps). Evidence
    for 2 × 500: a third-party CortexBench rerun says "returns are at most 1000 over 500 steps", and each
    DMC demo pickle (9.2 GiB for 100 demos) holds about 500 frames of 256² RGB per demo. With action
    repeat 2 over 500 policy steps the episode is dm_control's full 1000 control steps and the return
    (rewards summed over the repeated steps) stays on the 0–1000 scale the paper divides by 10.
  * **experts**: CortexBench's demos came from DDPG experts of URLB and cannot be downloaded; ours are
    state-based SAC experts (stable-baselines3) trained once and shipped under ``data/experts/dmc``
    (:mod:`spa_lite.embodied.experts`). Their measured returns are in each ``card.json``.
  * rendering: MuJoCo's ``Renderer`` on dm_control's model with shadows, reflections and multisampling
    off (as :class:`spa_lite.embodied.envs.PixelRenderer`): 0.6–1.0 ms a 64 px frame here, against
    12–17 ms for dm_control's ``physics.render`` (measured on this 2-core machine under load); the same
    camera and orientation (``tests/test_dmc.py`` correlates the two), without shadows and reflections.
    Images are rendered directly at the encoder's size, not at 256² then resized.
"""
from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from spa_lite.embodied.demos import load_episode_arrays, save_episode_arrays, source_text
from spa_lite.embodied.lookahead import Lookahead, LookaheadExpert
from spa_lite.embodied.envs import FastFrames
from spa_lite.utils.validate import check_range
from spa_lite.utils.hashing import file_sha1

ACTION_REPEAT = 2  # physics-control steps per policy step (see the module docstring)
HORIZON = 500  # policy steps per episode: 1000 dm_control steps
CAMERA_ID = 0  # CortexBench's ``camera: 0``


@dataclass(frozen=True)
class DMCTask:
    """One CortexBench DMC task: the kit's name, CortexBench's env id, dm_control's domain and task."""

    name: str
    cortexbench: str  # the env id in CortexBench's configs (gym id ``<id>-v1``)
    domain: str
    task: str


# CortexBench's order (eai-vc ``MV/launch_all_jobs.sh`` / the SPA paper's VC-1 table).
DMC_TASKS: dict[str, DMCTask] = {t.name: t for t in (
    DMCTask("walker-stand", "dmc_walker_stand", "walker", "stand"),
    DMCTask("walker-walk", "dmc_walker_walk", "walker", "walk"),
    DMCTask("reacher-easy", "dmc_reacher_easy", "reacher", "easy"),
    DMCTask("cheetah-run", "dmc_cheetah_run", "cheetah", "run"),
    DMCTask("finger-spin", "dmc_finger_spin", "finger", "spin"),
)}


def resolve_dmc_task(name) -> DMCTask:
    """A short name (``"walker-walk"``) or CortexBench id (``"dmc_walker_walk"``, ``-v1`` optional) → :class:`DMCTask`."""
    if isinstance(name, DMCTask):
        return name
    key = name[:-3] if isinstance(name, str) and name.endswith("-v1") else name
    for t in DMC_TASKS.values():
        if key in (t.name, t.cortexbench):
            return t
    raise ValueError(f"task={name!r} is not a DMControl task; allowed: {list(DMC_TASKS)} "
                     f"(or their CortexBench ids {[t.cortexbench for t in DMC_TASKS.values()]})")


def flat_observation(obs) -> np.ndarray:
    """dm_control's observation dict (an OrderedDict, fixed order) concatenated into one float32 vector."""
    return np.concatenate([np.asarray(v, dtype=np.float64).ravel() for v in obs.values()]).astype(np.float32)


class DMCEnv(FastFrames):
    """One dm_control suite task: seeded reset, action repeat 2, 500 policy steps, camera-0 frames.

    ``reset(seed)`` re-seeds the task's random state (the start pose / target) and returns the flat
    state vector (:func:`flat_observation`: the experts' input, the state ceiling's too).
    ``step(action)`` clips to the action bounds ([-1, 1] for all five tasks), repeats the action
    :data:`ACTION_REPEAT` times and returns (state, reward summed over the repeats, done, info);
    ``done`` is True after :data:`HORIZON` policy steps. An episode is a pure function of the seed
    and the actions. ``render(size)`` → uint8 [size, size, 3] from camera id 0, row 0 = top.
    """

    def __init__(self, task, action_repeat: int = ACTION_REPEAT, horizon: int = HORIZON) -> None:
        from dm_control import suite

        self.task = resolve_dmc_task(task)
        self.action_repeat = check_range("action_repeat", action_repeat, 1, 8, integer=True)
        self.horizon = check_range("horizon", horizon, 1, 1000 // action_repeat, integer=True)
        self._env = suite.load(self.task.domain, self.task.task, task_kwargs={"random": 0})
        self.physics = self._env.physics
        spec = self._env.action_spec()
        self.action_dim = int(spec.shape[0])
        self.action_low = np.asarray(spec.minimum, dtype=np.float64)
        self.action_high = np.asarray(spec.maximum, dtype=np.float64)
        self.state_dim = int(sum(int(np.prod(s.shape)) for s in self._env.observation_spec().values()))
        self._renderers: dict[int, object] = {}
        self._ts = None
        self.t = 0

    def reset(self, seed: int) -> np.ndarray:
        check_range("seed", seed, 0, integer=True)
        self._env.task._random = np.random.RandomState(int(seed))  # dm_control's Task.random
        self._ts = self._env.reset()
        self.t = 0
        return flat_observation(self._ts.observation)

    def step(self, action) -> tuple[np.ndarray, float, bool, dict]:
        if self._ts is None:
            raise RuntimeError("step() before reset(seed)")
        if self.t >= self.horizon:
            raise RuntimeError(f"the episode is over (horizon={self.horizon} policy steps); call reset(seed)")
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(self.action_dim), self.action_low, self.action_high)
        reward = 0.0
        for _ in range(self.action_repeat):
            self._ts = self._env.step(a)
            reward += float(self._ts.reward or 0.0)
            if self._ts.last():
                break
        self.t += 1
        done = self.t >= self.horizon or self._ts.last()
        return flat_observation(self._ts.observation), reward, bool(done), {"t": self.t}

    def state(self) -> np.ndarray:
        """The current flat state vector (as returned by ``reset`` / ``step``)."""
        return flat_observation(self._ts.observation)

    def snapshot(self) -> tuple:
        """The simulator's full state and the episode's counters, for :meth:`restore` (a lookahead expert's
        search, :mod:`spa_lite.embodied.lookahead`)."""
        from spa_lite.embodied.lookahead import mujoco_snapshot

        p = self.physics
        return (mujoco_snapshot(p.model.ptr, p.data.ptr), self._ts, self.t, self._env._step_count,
                self._env._reset_next_step)

    def restore(self, snap: tuple) -> None:
        """Back to a :meth:`snapshot` exactly: the episode goes on as if nothing had run since."""
        from spa_lite.embodied.lookahead import mujoco_restore

        sim, self._ts, self.t, self._env._step_count, self._env._reset_next_step = snap
        mujoco_restore(self.physics.model.ptr, self.physics.data.ptr, sim)

    def render(self, size: int = 64) -> np.ndarray:
        """Camera id 0 of the current state as uint8 [size, size, 3], row 0 = top."""
        return self._frame(self.physics.model.ptr, self.physics.data.ptr, CAMERA_ID, size)


def make_gym_env(task, seed: int = 0, action_repeat: int = ACTION_REPEAT, horizon: int = HORIZON):
    """A gymnasium ``Env`` over :class:`DMCEnv` for RL (stable-baselines3): flat float32 state
    observations, ``Box(-1, 1)`` actions, ``truncated`` at the horizon (never ``terminated``: DMC tasks
    have no terminal states, so SAC bootstraps through the time limit). Episode i of the adapter is
    seeded ``seed + i``; ``reset(seed=k)`` restarts the count at k."""
    from spa_lite.embodied.envs import seeded_gym_env

    env = DMCEnv(task, action_repeat=action_repeat, horizon=horizon)
    if not (np.all(env.action_low == -1) and np.all(env.action_high == 1)):
        env.close()
        raise ValueError(f"task={env.task.name!r} has action bounds other than [-1, 1]")
    return seeded_gym_env(env, seed)


# ----------------------------------------------------------------------------- expert demonstrations

DEMO_SEED_BASE = 1_000_000  # as spa_lite.embodied.demos / kitchen: demo k of seed s uses episode seed 1e6 + 1e4·s + k
PAPER_TASK_NAMES = {"walker-stand": "Walker Stand", "walker-walk": "Walker Walk", "reacher-easy": "Reacher Easy",
                    "cheetah-run": "Cheetah Run", "finger-spin": "Finger Spin"}  # data/paper/appx_vc1.csv (suite DMC)


def run_expert_episode(env: DMCEnv, policy, episode_seed: int, size: int | None = 64) -> dict:
    """One episode of ``policy`` (state → action, deterministic): ``actions`` float32 [T, A], ``state`` float32
    [T, S] and ``rewards`` [T] (summed over the action repeat), the ``frames`` (uint8 [T, size, size, 3], the
    frame before each action) unless ``size`` is None, ``return`` and ``episode_seed``. Rendering does not touch
    the physics, so an episode is the same with or without frames."""
    s = env.reset(int(episode_seed))
    frames, acts, states, rews = [], [], [], []
    done = False
    while not done:
        if size is not None:
            frames.append(env.render(size))
        a = np.asarray(policy(s), dtype=np.float32).reshape(env.action_dim)
        states.append(s)
        acts.append(a)
        s, r, done, _ = env.step(a)
        rews.append(r)
    out = {"actions": np.stack(acts), "state": np.stack(states), "rewards": np.array(rews, dtype=np.float32),
           "return": float(np.sum(rews)), "episode_seed": int(episode_seed)}
    if size is not None:
        out["frames"] = np.stack(frames)
    return out


# the tasks whose demos come from the actor plus a search in the simulator (spa_lite.embodied.lookahead): those
# whose SAC actor stays below the task's usual level (finger-spin: 800 alone, issue 30; the settings were chosen
# on the curve's starts, 2.5e6 + k, not the card's)
LOOKAHEAD = {"finger-spin": Lookahead(candidates=8, horizon=10, sigma=0.3)}


def expert_lookahead(task) -> Lookahead | None:
    """The search a task's demo expert runs around its actor (:data:`LOOKAHEAD`), or None: the actor alone."""
    return LOOKAHEAD.get(resolve_dmc_task(task).name)


def expert_id(task, out=None) -> str:
    """12 hex digits of the shipped expert's weights (``actor.pt``), and of the lookahead's settings and code where
    the task's demos plan (:data:`LOOKAHEAD`): part of the demo cache key, so demos of a re-trained expert or
    another search never mix with an older one's."""
    from spa_lite.embodied.expert_actor import actor_path

    path = actor_path("dmc", resolve_dmc_task(task).name, out)
    if not path.exists():
        raise FileNotFoundError(f"no shipped expert for task={resolve_dmc_task(task).name!r}: {path} is missing "
                                f"(python -m spa_lite.embodied.experts train --suite dmc --task {resolve_dmc_task(task).name})")
    la = expert_lookahead(task)
    if la is None:
        return file_sha1(path)
    src = file_sha1(path) + repr(asdict(la)) + source_text(LookaheadExpert, DMCEnv.snapshot, DMCEnv.restore)
    return hashlib.sha1(src.encode()).hexdigest()[:12]


def demo_cache_path(root, task: str, size: int | None, n: int, seed: int, expert: str,
                    min_return: float | None = None) -> Path:
    """The cache file of one demo set (``size=None``: unrendered, the state ceiling's)."""
    what = f"cam{CAMERA_ID}-{size}px" if size is not None else "state"
    keep = "" if min_return is None else f"-min{min_return:g}"
    return Path(root) / f"dmc-v1-{task}-{what}-r{ACTION_REPEAT}h{HORIZON}-n{n}-s{seed}{keep}-x{expert}.npz"


def collect_demos(task, n: int = 100, size: int | None = 64, seed: int = 0, root=None, experts=None,
                  min_return: float | None = None, max_attempts_factor: int = 3, progress: bool = True) -> list[dict]:
    """``n`` demonstrations of ``task`` by its shipped SAC expert (deterministic actions; plus the simulator search
    of :data:`LOOKAHEAD` for the tasks it names, seeded by each episode's seed), rendered from camera 0 at ``size`` px (``None``: no frames — the state ceiling's; the same episodes).

    Demo k of ``seed`` is episode seed 1e6 + 1e4·seed + k. **No filter by default** (``min_return=None``): every
    expert episode is kept, as CortexBench keeps all of its expert demos (each demo's ``return`` is recorded, and
    the set's returns are in :func:`demo_returns`). ``min_return=R`` keeps only episodes whose return is at least
    R, trying up to ``max_attempts_factor · n`` episode seeds (failed attempts count in k), for experts that fail
    on part of the starts (ours of reacher-easy: see its card). With ``root`` the set is cached as one ``.npz``
    (written atomically) keyed by the task, size, count, seed, filter and the expert's weights (:func:`expert_id`).
    """
    from spa_lite.embodied.expert_actor import DEFAULT_OUT, load_actor
    from spa_lite.utils.progress import progress as tqdm

    t = resolve_dmc_task(task)
    check_range("n", n, 1, integer=True)
    if size is not None:
        check_range("size", size, 8, 1024, integer=True)
    check_range("seed", seed, 0, integer=True)
    if min_return is not None:
        check_range("min_return", min_return, 0, 1000)
    check_range("max_attempts_factor", max_attempts_factor, 1, integer=True)
    out = DEFAULT_OUT if experts is None else experts
    path = (demo_cache_path(root, t.name, size, n, seed, expert_id(t, out), min_return) if root is not None
            else None)
    if path is not None and path.exists():
        return _load_demos(path)
    actor = load_actor("dmc", t.name, out)
    demos = []
    attempts = n if min_return is None else n * max_attempts_factor
    with DMCEnv(t) as env:
        la = expert_lookahead(t)
        plan = None if la is None else LookaheadExpert(env, actor, la)
        bar = tqdm(total=n, desc=f"demos dmc {t.name} {f'{size}px' if size else 'state'}", disable=not progress,
                   leave=False)
        for k in range(attempts):
            if len(demos) >= n:
                break
            episode_seed = DEMO_SEED_BASE + 10_000 * seed + k
            if plan is not None:
                plan.reset(episode_seed)
            ep = run_expert_episode(env, actor if plan is None else plan.act, episode_seed, size)
            if min_return is None or ep["return"] >= min_return:
                demos.append(ep)
                bar.update(1)
        bar.close()
    if len(demos) < n:
        raise RuntimeError(f"the {t.name} expert reached min_return={min_return} in only {len(demos)} of {attempts} "
                           f"episodes; n={n} not reached")
    if path is not None:
        _save_demos(path, demos)
    return demos


def demo_returns(demos: list[dict]) -> dict:
    r = np.array([d["return"] for d in demos])
    return {"n": int(len(r)), "mean": float(r.mean()), "std": float(r.std()), "min": float(r.min()), "max": float(r.max())}


_DEMO_STEPS = ("frames", "actions", "state", "rewards")  # per-step arrays of a cached demo set
_DEMO_SCALARS = {"episode_seed": int, "return": float}  # one value per episode


def _save_demos(path: Path, demos: list[dict]) -> None:
    save_episode_arrays(path, demos, _DEMO_STEPS, _DEMO_SCALARS)


def _load_demos(path: Path) -> list[dict]:
    return load_episode_arrays(path, _DEMO_STEPS, _DEMO_SCALARS)


source_text(LookaheadExpert, DMCEnv.snapshot, DMCEnv.restore)  # read now: the text of the code this process runs (expert ids)

__all__ = ["DMC_TASKS", "DMCTask", "resolve_dmc_task", "DMCEnv", "make_gym_env", "flat_observation", "LOOKAHEAD",
           "expert_lookahead",
           "ACTION_REPEAT", "HORIZON", "CAMERA_ID", "DEMO_SEED_BASE", "PAPER_TASK_NAMES", "run_expert_episode",
           "expert_id", "demo_cache_path", "collect_demos", "demo_returns"]
