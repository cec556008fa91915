"""TriFinger (reach-cube, move-cube) for the embodied evaluation: CortexBench's tasks rebuilt on trifinger-simulation 2.0.0.

CortexBench (facebookresearch/eai-vc ``cortexbench/trifinger_vc``; sources in ``docs/notes/cortexbench_issue14.md``
§2) runs its TriFinger tasks on a fork of trifinger_simulation (1.3.0 + ``fix_cube_base``, ``trifinger_meta``
platform, camera options) that is not installable. The released ``trifinger-simulation==2.0.0`` has the same
simulator core (pybullet, :class:`~trifinger_simulation.sim_finger.SimFinger`, the TriFinger cameras, the
coloured cube), but not these tasks. This module rebuilds them from CortexBench's task definitions:

* **timing**: simulation step 0.004 s, one policy step = 100 simulation steps (0.4 s); reach-cube 500 simulation
  steps = **5 policy steps**, move-cube 1000 = **10**;
* **action**: the change of the fingertip position(s) per policy step, in [-1, 1] per axis × ``max_a`` (5 cm
  reach, 8 cm move, CortexBench's per-step clip), added to the controller's *plan* (not to the measured
  position), followed along a straight line over the 100 simulation steps by CortexBench's impedance controller
  (Cartesian ``kp`` 300, ``kv`` 5, the position error capped at 1 cm, gravity compensation, torques clipped to the
  robot's 0.396 N·m). Reach moves finger 0 only (3-D; the others hold), move all three (9-D);
* **start**: the robot at CortexBench's ``q_nominal`` (−0.08, 1.15, −1.5 per finger); the cube (6.5 cm, the
  coloured cube v2) on the table, its centre uniform in a disc of radius 9 cm (the span of CortexBench's
  hard-coded reach positions) with a uniform yaw; reach fixes the cube (``fix_cube_base``: here mass 0, static);
  move's goal is a point 4–10 cm from the start (uniform distance and direction, kept in the 9 cm disc) — the
  distribution of CortexBench's move demos is not published (a stated choice);
* **observation**: camera60 (CortexBench's ``image_60``: the simple camera model at its default pose, FOV 52°,
  no shadows) at the encoder's size (270² there), and the fingertip positions (9, in cm) as proprioception.
  Move is goal-conditioned: the embedding of the goal frame (the expert's last frame of the same start, as
  CortexBench's the test demo's last frame) is appended;
* **score** (CortexBench's ``scaled_success`` at the last step, × 100): reach
  ``1 − min(1, max(‖ft0 − c‖ − w/2, 0) / (‖ft0_init − c‖ − w/2))``; move ``max(0, 1 − ‖c − g‖ / ‖c_init − g‖)``
  (position only).

Differences to CortexBench, besides the version: ``trifingerpro`` instead of the fork's ``trifinger_meta`` (the
NYU urdf with a black table; not shipped by 2.0.0); a static cube by mass 0; the start and goal sampling above;
the experts (below) instead of CortexBench's demos (``trifinger_demos.zip``, a download); evaluation episodes
are fresh starts from the same distribution (episode seeds), not replays of 25 held-out demos.

Experts (scripted, privileged; :class:`ReachExpert`, :class:`MoveExpert`): reach drives fingertip 0 along a
straight line to the cube's centre (at most ``max_a`` per axis and step; the cube stops it at its face); move
picks contact points on two opposite faces of the cube (the assignment of fingers to faces with the shortest
approach), goes above them, down beside the cube, squeezes and carries the cube to the goal in steps of at
most 3 cm. Their measured scores are in each demo set's summary and in ``docs/notes``.
"""
from __future__ import annotations

import hashlib
import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spa_lite.embodied.demos import load_episode_arrays, save_episode_arrays, source_text
from spa_lite.utils.validate import check_range

TIME_STEP = 0.004  # s per simulation step (CortexBench's json)
SIM_STEPS_PER_ACTION = 100  # downsample_time_step 0.4 s / 0.004 s
Q_NOMINAL = np.array([-0.08, 1.15, -1.5] * 3)  # CortexBench's initial joint angles (cube_reach.py / move_cube)
CUBE_HALF = 0.0325  # m: move_cube._CUBE_WIDTH / 2
TIP_RADIUS = 0.0095  # m: the trifingerpro fingertip sphere, used only by the move expert's contact points
START_RADIUS = 0.09  # m: cube centres uniform in this disc (CortexBench's reach positions span about ±9 cm)
GOAL_DIST = (0.04, 0.10)  # m: move's goal distance from the start (a stated choice: not published)
KP, KV, MAX_X_ERR = 300.0, 5.0, 0.01  # CortexBench's ImpedanceController defaults
MAX_TORQUE = 0.396  # N·m: trifingerpro's torque limit
CAMERA60 = {"position": (0.2496, 0.2458, 0.4190), "orientation": (0.3760, 0.8690, -0.2918, -0.1354), "fov": 52}
CAMERA = "camera60"
DEMO_SEED_BASE = 1_000_000  # as the other suites: demo k of seed s uses episode seed 1e6 + 1e4·s + k
PAPER_TASK_NAMES = {"reach-cube": "Reach Cube", "move-cube": "Move Cube"}  # data/paper/appx_vc1.csv (suite TF)


@dataclass(frozen=True)
class TriFingerTask:
    """One CortexBench TriFinger task and the protocol's numbers."""

    name: str
    cortexbench: str  # CortexBench's task name
    sim_steps: int  # simulation steps per episode (REACH_EPISODE_LENGTH / MOVE_CUBE_EPISODE)
    fingers: tuple[int, ...]  # the fingers the action moves
    max_a: float  # m per axis and policy step (CortexBench's clip)
    fix_cube: bool
    goal_conditioned: bool  # the goal frame's embedding is a policy input
    bc_epochs: int  # CortexBench's BC epochs (bc_default.yaml / the task's json)
    eval_every: int  # CortexBench evaluates every N epochs and logs the running maximum

    @property
    def horizon(self) -> int:
        return self.sim_steps // SIM_STEPS_PER_ACTION

    @property
    def act_dim(self) -> int:
        return 3 * len(self.fingers)

    @property
    def state_dim(self) -> int:
        # fingertips (9) + cube position (3) [+ cube quaternion (4) + goal position (3)], in cm (quaternion as is)
        return 12 + (7 if self.goal_conditioned else 0)


TRIFINGER_TASKS: dict[str, TriFingerTask] = {t.name: t for t in (
    TriFingerTask("reach-cube", "reach_cube", 500, (0,), 0.05, True, False, 100, 5),
    TriFingerTask("move-cube", "move_cube", 1000, (0, 1, 2), 0.08, False, True, 1000, 25),
)}  # the paper's VC-1 table order
PROPRIO_DIM = 9  # the fingertip positions (cm): CortexBench's ``ftpos`` part of ``ftpos_obj``


def resolve_trifinger_task(name) -> TriFingerTask:
    """``"reach-cube"``, ``"reach_cube"`` or ``"Reach Cube"`` → :class:`TriFingerTask`; anything else raises, listing them."""
    if isinstance(name, TriFingerTask):
        return name
    for t in TRIFINGER_TASKS.values():
        if name in (t.name, t.cortexbench, PAPER_TASK_NAMES[t.name]):
            return t
    raise ValueError(f"task={name!r} is not a TriFinger task; allowed: {list(TRIFINGER_TASKS)} "
                     f"(or {[t.cortexbench for t in TRIFINGER_TASKS.values()]})")


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])  # (x, y, z, w), pybullet's order


def sample_start(task, seed: int) -> dict:
    """The episode's start: cube centre, yaw and (move) goal centre, from ``seed`` alone (metres)."""
    t = resolve_trifinger_task(task)
    rng = np.random.default_rng([int(seed), 7])
    r, a = START_RADIUS * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
    cube = np.array([r * np.cos(a), r * np.sin(a), CUBE_HALF])
    yaw = float(rng.uniform(-np.pi, np.pi))
    goal = cube.copy()
    if t.goal_conditioned:
        for _ in range(1000):
            d, b = rng.uniform(*GOAL_DIST), rng.uniform(0, 2 * np.pi)
            g = cube + [d * np.cos(b), d * np.sin(b), 0.0]
            if np.hypot(g[0], g[1]) <= START_RADIUS:
                goal = g
                break
    return {"cube": cube, "yaw": yaw, "goal": goal}


class TriFingerEnv:
    """One TriFinger task: ``reset(seed)`` → state, ``step(a)`` → (state, reward, done, info), ``render(size)``.

    The state (:attr:`TriFingerTask.state_dim`, cm): fingertips (9), cube centre (3) [, cube quaternion (4), goal
    centre (3)]. ``a`` in [-1, 1]^act_dim, × ``max_a``. ``reward`` is the change of :meth:`scaled_success`, so an
    episode's return is its final scaled success minus its initial one. Deterministic given the seed.
    """

    def __init__(self, task, horizon: int | None = None) -> None:
        import pybullet
        from trifinger_simulation import collision_objects, sim_finger

        self.task = resolve_trifinger_task(task)
        self.horizon = self.task.horizon if horizon is None else check_range("horizon", horizon, 1,
                                                                             self.task.horizon, integer=True)
        self._pb = pybullet
        self.finger = sim_finger.SimFinger("trifingerpro", time_step=TIME_STEP)
        self._cid = self.finger._pybullet_client_id
        self.cube = collision_objects.ColoredCubeV2(position=(0, 0, CUBE_HALF), pybullet_client_id=self._cid)
        if self.task.fix_cube:
            pybullet.changeDynamics(self.cube._object_id, -1, mass=0.0, physicsClientId=self._cid)
        kin = self.finger.kinematics
        self._model, self._data, self._tips = kin.robot_model, kin.data, list(kin.tip_link_ids)
        self._cameras: dict[int, object] = {}
        self._start: dict | None = None
        self.t = 0

    # ------------------------------------------------------------------ kinematics and control
    def _kin(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fingertip positions [9], their linear Jacobian [9, 9] and the gravity torques [9] at ``q``."""
        import pinocchio

        m, d = self._model, self._data
        pinocchio.computeJointJacobians(m, d, q)
        pinocchio.framesForwardKinematics(m, d, q)
        x = np.concatenate([d.oMf[f].translation for f in self._tips])
        jac = np.concatenate([pinocchio.getFrameJacobian(m, d, f, pinocchio.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
                              for f in self._tips])
        return x, jac, pinocchio.computeGeneralizedGravity(m, d, q)

    def _joints(self) -> tuple[np.ndarray, np.ndarray]:
        o = self.finger._get_latest_observation()
        return np.asarray(o.position, dtype=float), np.asarray(o.velocity, dtype=float)

    def fingertips(self) -> np.ndarray:
        """Measured fingertip positions [9] (m)."""
        return self._kin(self._joints()[0])[0]

    def cube_pose(self) -> tuple[np.ndarray, np.ndarray]:
        p, q = self._pb.getBasePositionAndOrientation(self.cube._object_id, physicsClientId=self._cid)
        return np.asarray(p, dtype=float), np.asarray(q, dtype=float)

    # ------------------------------------------------------------------ episode
    def reset(self, seed: int) -> np.ndarray:
        self._start = sample_start(self.task, seed)
        self.finger.reset_finger_positions_and_velocities(Q_NOMINAL)
        pb = self._pb
        pb.resetBasePositionAndOrientation(self.cube._object_id, self._start["cube"].tolist(),
                                           _yaw_quat(self._start["yaw"]).tolist(), physicsClientId=self._cid)
        pb.resetBaseVelocity(self.cube._object_id, [0, 0, 0], [0, 0, 0], physicsClientId=self._cid)
        self.plan = self.fingertips()
        self.ft_init = self.plan.copy()
        self.cube_init = self._start["cube"].copy()
        self.goal = self._start["goal"].copy()
        self.t = 0
        self._last = self.scaled_success()
        return self.state()

    def state(self) -> np.ndarray:
        c, q = self.cube_pose()
        parts = [100 * self.fingertips(), 100 * c]
        if self.task.goal_conditioned:
            parts += [q, 100 * self.goal]
        return np.concatenate(parts).astype(np.float32)

    def proprio(self) -> np.ndarray:
        return (100 * self.fingertips()).astype(np.float32)

    def step(self, action) -> tuple[np.ndarray, float, bool, dict]:
        if self._start is None:
            raise RuntimeError("step() before reset(seed)")
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (self.task.act_dim,):
            raise ValueError(f"action has shape {a.shape}; task {self.task.name!r} takes ({self.task.act_dim},)")
        delta = np.zeros(9)
        for k, f in enumerate(self.task.fingers):
            delta[3 * f:3 * f + 3] = np.clip(a[3 * k:3 * k + 3], -1.0, 1.0) * self.task.max_a
        n = SIM_STEPS_PER_ACTION
        v_des = delta / (n * TIME_STEP)
        for i in range(n):
            q, dq = self._joints()
            x, jac, g = self._kin(q)
            err = (self.plan + (i + 1) / n * delta - x).reshape(3, 3)
            norm = np.linalg.norm(err, axis=1, keepdims=True)
            err = np.where(norm > MAX_X_ERR, err * MAX_X_ERR / np.maximum(norm, 1e-12), err).reshape(9)
            force = KP * err + KV * (v_des - jac @ dq)
            tau = np.clip(jac.T @ force + g, -MAX_TORQUE, MAX_TORQUE)
            self.finger.append_desired_action(self.finger.Action(torque=tau))
        self.plan = self.plan + delta
        self.t += 1
        s = self.scaled_success()
        r, self._last = s - self._last, s
        return self.state(), float(r), self.t >= self.horizon, {"scaled_success": s}

    def scaled_success(self) -> float:
        """CortexBench's ``scaled_success`` of the current state, in [0, 1]."""
        c, _ = self.cube_pose()
        if self.task.goal_conditioned:
            d0 = np.linalg.norm(self.cube_init - self.goal)
            return float(max(0.0, 1.0 - np.linalg.norm(c - self.goal) / d0)) if d0 > 0 else 1.0
        ft0, ft0_init = self.fingertips()[:3], self.ft_init[:3]
        d0 = max(np.linalg.norm(ft0_init - c) - CUBE_HALF, 1e-9)
        return float(1.0 - min(1.0, max(np.linalg.norm(ft0 - c) - CUBE_HALF, 0.0) / d0))

    def success(self) -> float:  # the suite's per-episode outcome reads it at the end
        return self.scaled_success()

    # ------------------------------------------------------------------ camera
    def render(self, size: int = 64) -> np.ndarray:
        """camera60 as uint8 [size, size, 3] (pybullet's TinyRenderer on the CPU; no shadows)."""
        from trifinger_simulation import camera

        check_range("size", size, 8, 1024, integer=True)
        if size not in self._cameras:
            self._cameras[size] = camera.Camera(list(CAMERA60["position"]), list(CAMERA60["orientation"]),
                                                image_size=(size, size), field_of_view=CAMERA60["fov"],
                                                pybullet_client_id=self._cid)
        img = self._cameras[size].get_image(renderer=self._pb.ER_TINY_RENDERER)
        return np.ascontiguousarray(np.asarray(img, dtype=np.uint8).reshape(size, size, -1)[..., :3])

    def close(self) -> None:
        f = getattr(self, "finger", None)
        if f is not None:
            try:
                f._disconnect_from_pybullet()
            except Exception:
                pass
            self.finger = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ----------------------------------------------------------------------------- experts

@dataclass(frozen=True)
class MoveScript:
    """The move expert's settings (m)."""

    above: float = 0.05  # height of the approach above the contact points
    clearance: float = 0.025  # contact points pushed out from the faces before closing in
    squeeze: float = 0.006  # the closing target lies this far inside the face (the impedance's grip force)
    spread: float = 0.018  # two fingers on one face sit this far apart along it
    carry_step: float = 0.03  # carry at most this far per step
    lift: float = 0.008  # the cube is carried this far above the table
    height: float = 0.0  # contact points this far above the cube's centre
    approach_steps: int = 2  # policy steps to get above the contact points
    facing_weight: float = 0.1  # m of approach traded per unit of a face looking towards its finger


class ReachExpert:
    """Fingertip 0 along a straight line to the cube's centre, at most ``max_a`` per axis and step."""

    def __init__(self, env: TriFingerEnv) -> None:
        if env.task.name != "reach-cube":
            raise ValueError(f"ReachExpert needs reach-cube, got task={env.task.name!r}")
        self.env = env

    def reset(self) -> None:
        pass

    def __call__(self) -> np.ndarray:
        c, _ = self.env.cube_pose()
        return np.clip((c - self.env.plan[:3]) / self.env.task.max_a, -1.0, 1.0).astype(np.float32)


class MoveExpert:
    """Scripted move-cube: contact points on two opposite faces, above them, down, squeeze, carry to the goal.

    The plan is a function of the step index and the start (cube pose, goal) read at :meth:`reset`; the action
    takes the controller's plan to the step's targets (at most ``max_a`` per axis)."""

    def __init__(self, env: TriFingerEnv, script: MoveScript = MoveScript()) -> None:
        if env.task.name != "move-cube":
            raise ValueError(f"MoveExpert needs move-cube, got task={env.task.name!r}")
        self.env, self.s = env, script
        self.contacts: np.ndarray | None = None

    def reset(self) -> None:
        env, s = self.env, self.s
        c, q = env.cube_pose()
        yaw = 2 * np.arctan2(q[2], q[3])
        ax = [np.array([np.cos(yaw + k * np.pi / 2), np.sin(yaw + k * np.pi / 2), 0.0]) for k in range(2)]
        ft = env.fingertips().reshape(3, 3)
        home = env.ft_init.reshape(3, 3)[:, :2] - c[:2]  # where each finger comes from, seen from the cube
        self._home = home / np.linalg.norm(home, axis=1, keepdims=True)
        best, best_cost = None, np.inf
        for u, v in ((ax[0], ax[1]), (ax[1], ax[0])):
            for signs in itertools.product((1, -1), repeat=3):
                if len(set(signs)) < 2:
                    continue  # both faces
                pts = []
                for f, sg in enumerate(signs):
                    same = [g for g in range(3) if signs[g] == sg]
                    off = 0.0 if len(same) == 1 else (s.spread if same.index(f) == 0 else -s.spread) * sg
                    pts.append(sg * u * (CUBE_HALF + TIP_RADIUS) + v * off)
                pts = np.array(pts)
                # a finger reaches a face that looks towards it: a face looking away makes its links cross the cube
                facing = sum(float(np.dot(sg * u[:2], self._home[f])) for f, sg in enumerate(signs))
                cost = np.linalg.norm(ft - (c + pts), axis=1).sum() - s.facing_weight * facing
                if cost < best_cost:
                    best, best_cost, normals = pts, cost, np.array([sg * u for sg in signs])
        self.rel, self.normals = best, normals  # contact offsets from the cube centre, outward normals
        self.cube0, self.goal = c.copy(), env.goal.copy()

    def targets(self, t: int) -> np.ndarray:
        """Fingertip targets [3, 3] for policy step ``t`` (0-based)."""
        s = self.s
        base = self.cube0 + self.rel + [0, 0, s.height]
        out = base + self.normals * s.clearance
        if t < s.approach_steps:
            return out + [0, 0, s.above]
        if t == s.approach_steps:
            return out
        grip = base - self.normals * (s.squeeze + TIP_RADIUS)
        if t == s.approach_steps + 1:
            return grip
        # carry, closed loop: the grip moves by the cube's remaining offset to the goal (at most carry_step)
        c, _ = self.env.cube_pose()
        move = (self.goal - c) * [1, 1, 0]
        n = np.linalg.norm(move)
        move = move * min(1.0, s.carry_step / max(n, 1e-9))
        plan = self.env.plan.reshape(3, 3)
        if t == s.approach_steps + 2:
            plan = plan + [0, 0, s.lift]
        return plan + move

    def __call__(self) -> np.ndarray:
        env = self.env
        d = (self.targets(env.t).reshape(9) - env.plan) / env.task.max_a
        return np.clip(d, -1.0, 1.0).astype(np.float32)


def _expert_class(task: TriFingerTask):
    return ReachExpert if task.name == "reach-cube" else MoveExpert


def expert_id(task) -> str:
    """12 hex digits naming a task's expert (its source, settings and the env's sampling): the demo cache key."""
    t = resolve_trifinger_task(task)
    src = source_text(_expert_class(t)) + repr(MoveScript()) + source_text(sample_start)
    src += source_text(TriFingerEnv.step)
    return hashlib.sha1(src.encode()).hexdigest()[:12]


def make_expert(env: TriFingerEnv):
    return _expert_class(env.task)(env)


def run_expert_episode(env: TriFingerEnv, episode_seed: int, size: int | None = 64, expert=None) -> dict:
    """One expert episode: ``actions`` [T, A]; ``state`` [T+1, S] and ``frames`` (uint8 [T+1, size, size, 3], unless
    ``size`` is None) **including the final observation** (move's goal frame; the policy's inputs are the first T);
    ``scaled_success`` (at the end), ``return`` and ``episode_seed``."""
    s = env.reset(int(episode_seed))
    expert = make_expert(env) if expert is None else expert
    expert.reset()
    frames, acts, states, ret, done = [], [], [s], 0.0, False
    while not done:
        if size is not None:
            frames.append(env.render(size))
        a = expert()
        acts.append(a)
        s, r, done, _ = env.step(a)
        states.append(s)
        ret += r
    if size is not None:
        frames.append(env.render(size))
    out = {"actions": np.stack(acts), "state": np.stack(states), "scaled_success": float(env.scaled_success()),
           "return": float(ret), "episode_seed": int(episode_seed)}
    if size is not None:
        out["frames"] = np.stack(frames)
    return out


def goal_frame(env: TriFingerEnv, episode_seed: int, size: int) -> np.ndarray:
    """Move's goal image for an evaluation episode: the expert's last frame from the same start (CortexBench uses
    its test demo's last frame); the env is reset to that start afterwards."""
    run_expert_episode(env, episode_seed, None)
    img = env.render(size)
    env.reset(int(episode_seed))
    return img


def demo_cache_path(root, task: str, size: int | None, n: int, seed: int, expert: str) -> Path:
    what = f"{CAMERA}-{size}px" if size is not None else "state"
    return Path(root) / f"trifinger-{task}-{what}-h{TRIFINGER_TASKS[task].horizon}-n{n}-s{seed}-x{expert}.npz"


def collect_demos(task, n: int = 100, size: int | None = 64, seed: int = 0, root=None, progress: bool = True) -> list[dict]:
    """``n`` expert demonstrations (every episode kept, as CortexBench's demo set; their scaled success is
    recorded) rendered from camera60 at ``size`` px (``None``: no frames). Demo k uses episode seed
    1e6 + 1e4·seed + k. Cached as one ``.npz`` under ``root`` (atomic), keyed by task, size, count, seed and expert."""
    from spa_lite.utils.progress import progress as tqdm

    t = resolve_trifinger_task(task)
    check_range("n", n, 1, integer=True)
    if size is not None:
        check_range("size", size, 8, 1024, integer=True)
    check_range("seed", seed, 0, integer=True)
    path = demo_cache_path(root, t.name, size, n, seed, expert_id(t)) if root is not None else None
    if path is not None and path.exists():
        return _load_demos(path)
    demos = []
    with TriFingerEnv(t) as env:
        expert = make_expert(env)
        for k in tqdm(range(n), desc=f"demos trifinger {t.name} {f'{size}px' if size else 'state'}",
                      disable=not progress, leave=False):
            demos.append(run_expert_episode(env, DEMO_SEED_BASE + 10_000 * seed + k, size, expert))
    if path is not None:
        _save_demos(path, demos)
    return demos


def demo_stats(demos: list[dict]) -> dict:
    s = np.array([d["scaled_success"] for d in demos])
    return {"n": int(len(s)), "scaled_success_mean": float(s.mean()), "scaled_success_min": float(s.min()),
            "scaled_success_p10": float(np.percentile(s, 10)),
            "seeds": [int(d["episode_seed"]) for d in demos][:3] + ["..."]}


_DEMO_STEPS = ("frames", "actions", "state")
_DEMO_SCALARS = {"episode_seed": int, "return": float, "scaled_success": float}


def _save_demos(path: Path, demos: list[dict]) -> None:
    save_episode_arrays(path, demos, _DEMO_STEPS, _DEMO_SCALARS)


def _load_demos(path: Path) -> list[dict]:
    return load_episode_arrays(path, _DEMO_STEPS, _DEMO_SCALARS)


source_text(ReachExpert), source_text(MoveExpert), source_text(sample_start), source_text(TriFingerEnv.step)  # read now

__all__ = ["TRIFINGER_TASKS", "TriFingerTask", "TriFingerEnv", "resolve_trifinger_task", "sample_start", "ReachExpert",
           "MoveExpert", "MoveScript", "expert_id", "make_expert", "run_expert_episode", "goal_frame", "collect_demos",
           "demo_cache_path", "demo_stats", "PROPRIO_DIM", "CAMERA", "CAMERA60", "DEMO_SEED_BASE", "PAPER_TASK_NAMES",
           "TIME_STEP", "SIM_STEPS_PER_ACTION", "Q_NOMINAL"]
