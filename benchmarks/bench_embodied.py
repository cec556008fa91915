"""Wall and CPU time per rollout step (render + encoder + policy + physics, split out) at several
image sizes, the state policy's step, one BC training, and the projected minutes of each named
budget's evaluation (spa_lite.embodied.budgets) for N pixel encoders + the state ceiling on the
five VC-1 tasks. Writes results/bench/embodied.json.

Also (``--suites``): Franka Kitchen's step (R3M protocol, :mod:`spa_lite.embodied.kitchen_eval`: render a
view + encode + policy + physics; the blind and state policies' steps) with the projected minutes of
each kitchen budget, and the Diffusion-Policy Meta-World costs (:mod:`spa_lite.embodied.diffusion`: one
training step at batch 128 and one DDIM plan, for the CPU-sized MLP and Diffusion Policy's U-Net) with
the projected minutes of each DP budget; DMControl's and Adroit's steps (camera 0 / ``vil_camera`` + encode +
policy + physics, and the state ceiling's) with projections at each suite's sizes; TriFinger's (camera60 +
encode + CortexBench's 2000x2000 MLP + 100 simulation steps of the impedance controller, move's goal frame
apart); and the sum over the suites of a VC-1 evaluation over its 14 tasks.

    MUJOCO_GL=egl OMP_NUM_THREADS=1 python benchmarks/bench_embodied.py [--steps 100] [--encoders 3] [--workers 2]
        [--suites metaworld,kitchen,dp,dmc,adroit,trifinger]

The projection assumes an otherwise idle machine: rollouts and BC trainings spread over the
workers (the runner trains a task's seeds in parallel and rolls episodes out in parallel), demo
collection and demo features in one process. On a shared machine every number is slower.
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from spa_lite import load_encoder  # noqa: E402
from spa_lite.embodied.bc import BCConfig, train_snapshots  # noqa: E402
from spa_lite.embodied.budgets import BUDGETS, Budget  # noqa: E402
from spa_lite.embodied.envs import PixelRenderer, frames_to_tensor, make_env, reset_env  # noqa: E402
from spa_lite.embodied.policy import BCPolicy, HistoryBuffer, PolicyConfig  # noqa: E402
from spa_lite.embodied.tasks import VC1_METAWORLD_TASKS  # noqa: E402
from spa_lite.utils.env import environment_info  # noqa: E402
from spa_lite.utils.io import atomic_write_json  # noqa: E402

PARTS = ("render", "encoder", "policy", "physics")


def step_times(size: int | None, steps: int, encoder) -> dict:
    """ms per step (wall and CPU) of a pixel policy at ``size`` px, or the state policy (size None)."""
    env = make_env("drawer-open")
    obs = reset_env(env, 100)
    ren = PixelRenderer(env, size, "top_cap2") if size else None
    pol = BCPolicy(PolicyConfig(in_dim=3 * encoder.embed_dim + 4 if size else 39)).eval()
    buf = HistoryBuffer(3)
    wall, cpu = dict.fromkeys(PARTS, 0.0), dict.fromkeys(PARTS, 0.0)
    if ren is not None:
        ren.render(env.data)  # warm-up
    with torch.no_grad():
        for _ in range(steps):
            marks = [(time.perf_counter(), time.process_time())]
            f = ren.render(env.data) if ren is not None else None
            marks.append((time.perf_counter(), time.process_time()))
            e = encoder.forward_features(frames_to_tensor(f[None]))["cls"][0] if ren is not None else None
            marks.append((time.perf_counter(), time.process_time()))
            x = (torch.cat([buf.push(e), torch.as_tensor(obs[:4], dtype=torch.float32)]) if ren is not None
                 else torch.as_tensor(obs, dtype=torch.float32))[None]
            a = pol(x)[0].numpy()
            marks.append((time.perf_counter(), time.process_time()))
            obs = env.step(np.clip(a, -1, 1))[0]
            marks.append((time.perf_counter(), time.process_time()))
            for k, (a0, a1) in zip(PARTS, zip(marks[:-1], marks[1:])):
                wall[k] += a1[0] - a0[0]
                cpu[k] += a1[1] - a0[1]
    if ren is not None:
        ren.close()
    env.close()
    out = {f"{k}_ms": round(1e3 * v / steps, 3) for k, v in wall.items()}
    out["total_ms"] = round(sum(out.values()), 3)
    out["total_cpu_ms"] = round(1e3 * sum(cpu.values()) / steps, 3)
    if size:
        frames = np.random.default_rng(0).integers(0, 255, (256, size, size, 3), dtype=np.uint8)
        with torch.no_grad():
            t0 = time.perf_counter()
            encoder.forward_features(frames_to_tensor(frames))
            out["encoder_batched_ms_per_frame"] = round(1e3 * (time.perf_counter() - t0) / 256, 3)
    return out


def bc_seconds(demos: int, horizon: int, in_dim: int, epochs: int = 100, act_dim: int = 4, **bc) -> float:
    """Seconds of one BC training (one thread, as the runner trains) on demos x horizon steps; ``bc``: other
    :class:`BCConfig` fields (TriFinger's policy and batch)."""
    x, y = torch.randn(demos * horizon, in_dim), torch.rand(demos * horizon, act_dim) * 2 - 1
    train_snapshots(x[:512], y[:512], BCConfig(epochs=1, **bc), seed=0)  # warm-up (first Adam step imports)
    t0 = time.perf_counter()
    train_snapshots(x, y, BCConfig(epochs=2, **bc), seed=0)
    return (time.perf_counter() - t0) / 2 * epochs


def projection(budget, r: dict, state: dict, encoders: int, workers: int, bc_pix: float, bc_state: float,
               evals: int = 1) -> dict:
    """Minutes of a Meta-World budget; ``evals``: evaluations per (task, seed) (VC-1's running max: every 5 of 100
    epochs = 20; the kit's Meta-World budgets evaluate once, after the last epoch)."""
    tasks, seeds = len(VC1_METAWORLD_TASKS), len(budget.seeds)
    steps = budget.demos * budget.horizon
    demo_s = tasks * steps * (r["render_ms"] + r["physics_ms"]) / 1e3 + tasks * steps * state["physics_ms"] / 1e3
    feat_s = encoders * tasks * steps * r["encoder_batched_ms_per_frame"] / 1e3
    trials = tasks * seeds * budget.episodes * budget.horizon * evals
    roll_s = (encoders * trials * r["total_ms"] + trials * state["total_ms"]) / 1e3 / workers
    bc_s = float(tasks * np.ceil(seeds / workers) * (encoders * bc_pix + bc_state))
    return {"budget": budget.name, "tasks": tasks, "demos": budget.demos, "seeds": seeds, "episodes": budget.episodes,
            "horizon": budget.horizon, "evaluations": evals, "encoders": encoders, "ceiling": True, "workers": workers,
            "demo_collection_min": round(demo_s / 60, 1), "demo_features_min": round(feat_s / 60, 2),
            "bc_training_min": round(float(bc_s) / 60, 1), "rollouts_min": round(roll_s / 60, 1),
            "total_min": round((demo_s + feat_s + roll_s + bc_s) / 60, 1)}


def kitchen_step_times(size: int | None, steps: int, encoder, mode: str = "pixels") -> dict:
    """ms per Franka Kitchen step: render ``left_cap2`` + encode + policy + physics (``mode="pixels"``), or the
    state / blind policy's (no render, no encoder)."""
    from spa_lite.embodied.kitchen import KitchenEnv

    env = KitchenEnv("microwave")
    proprio = env.reset(100)
    in_dim = {"pixels": encoder.embed_dim + 9, "state": len(env.state()), "proprio": 9}[mode]
    pol = BCPolicy(PolicyConfig(in_dim=in_dim, act_dim=9, layers=2, activation="tanh")).eval()
    wall = dict.fromkeys(PARTS, 0.0)
    if mode == "pixels":
        env.render("left_cap2", size)  # warm-up
    with torch.no_grad():
        for _ in range(steps):
            t = [time.perf_counter()]
            f = env.render("left_cap2", size) if mode == "pixels" else None
            t.append(time.perf_counter())
            e = encoder.forward_features(frames_to_tensor(f[None]))["cls"] if f is not None else None
            t.append(time.perf_counter())
            x = {"pixels": lambda: torch.cat([e, torch.as_tensor(proprio)[None]], 1),
                 "state": lambda: torch.as_tensor(env.state())[None], "proprio": lambda: torch.as_tensor(proprio)[None]}[mode]()
            a = pol(x)[0].numpy()
            t.append(time.perf_counter())
            proprio = env.step(a)[0]
            t.append(time.perf_counter())
            for k, a0, a1 in zip(PARTS, t[:-1], t[1:]):
                wall[k] += a1 - a0
    env.close()
    out = {f"{k}_ms": round(1e3 * v / steps, 3) for k, v in wall.items()}
    out["total_ms"] = round(sum(out.values()), 3)
    return out


def kitchen_projection(budget, pix: dict, noimg: dict, encoders: int, workers: int, in_dim: int) -> dict:
    """Minutes of a kitchen budget for ``encoders`` pixel encoders + the blind control + the state ceiling."""
    from spa_lite.embodied.kitchen import KITCHEN_TASKS

    h = float(np.mean([KITCHEN_TASKS[t].horizon for t in budget.tasks]))
    tasks, views, seeds = len(budget.tasks), len(budget.views), len(budget.seeds)
    demo_s = tasks * views * budget.demos * h * (pix["render_ms"] + pix["physics_ms"]) / 1e3
    evals = max(1, budget.steps // budget.eval_every) if budget.eval_every else 1
    trials = tasks * seeds * budget.episodes * h * evals
    roll_s = (encoders * views * trials * pix["total_ms"] + 2 * trials * noimg["total_ms"]) / 1e3 / workers
    x, y = torch.randn(budget.demos * int(h), in_dim), torch.rand(budget.demos * int(h), 9) * 2 - 1
    bcc = BCConfig(epochs=1, batch_size=32, hidden=256, layers=2, activation="tanh")
    t0 = time.perf_counter()
    train_snapshots(x, y, bcc, seed=0)
    per_step = (time.perf_counter() - t0) / np.ceil(len(x) / 32)
    bc_s = tasks * (encoders * views + 2) * np.ceil(seeds / workers) * budget.steps * per_step
    return {"budget": budget.name, "tasks": tasks, "views": views, "seeds": seeds, "episodes": budget.episodes,
            "evaluations": evals, "mean_horizon": h, "encoders": encoders, "controls": ["blind", "state"],
            "workers": workers, "bc_step_ms": round(float(1e3 * per_step), 3),
            "demo_collection_min": round(demo_s / 60, 1), "bc_training_min": round(float(bc_s) / 60, 1),
            "rollouts_min": round(roll_s / 60, 1), "total_min": round(float(demo_s + roll_s + bc_s) / 60, 1)}


def dp_costs(encoder, repeats: int = 5) -> dict:
    """ms of one Diffusion-Policy training step (batch 128) and one DDIM plan, per network."""
    from spa_lite.embodied.diffusion import DiffusionPolicy, DiffusionPolicyConfig

    out = {}
    obs_dim = encoder.embed_dim + 4
    for net in ("mlp", "unet"):
        cfg = DiffusionPolicyConfig(network=net)
        pol = DiffusionPolicy(cfg, obs_dim)
        obs, act = torch.randn(128, cfg.obs_horizon, obs_dim), torch.rand(128, cfg.pred_horizon, 4) * 2 - 1
        pol.fit_normalizers(obs.flatten(0, 1), act.flatten(0, 1))
        opt = torch.optim.AdamW(pol.parameters(), lr=cfg.lr)
        g = torch.Generator().manual_seed(0)
        t0 = time.perf_counter()
        for _ in range(repeats):
            loss = pol.loss(obs, act, g)
            opt.zero_grad()
            loss.backward()
            opt.step()
        train_ms = 1e3 * (time.perf_counter() - t0) / repeats
        t0 = time.perf_counter()
        for _ in range(repeats):
            pol.act(obs[0], g)
        out[net] = {"train_step_ms": round(train_ms, 2), "ddim_plan_ms": round(1e3 * (time.perf_counter() - t0) / repeats, 2),
                    "params": sum(p.numel() for p in pol.parameters())}
    return out


def dp_projection(budget, r: dict, dp: dict, encoders: int, workers: int) -> dict:
    """Minutes of a DP budget for ``encoders`` encoders: demos, training (epochs over the windows) and rollouts."""
    from spa_lite.embodied.diffusion import DiffusionPolicyConfig

    cfg = DiffusionPolicyConfig(network=budget.network)
    tasks, seeds = len(budget.tasks), len(budget.seeds)
    windows = budget.demos * (budget.horizon + cfg.action_horizon)
    train_s = tasks * seeds * encoders * budget.epochs * np.ceil(windows / 128) * dp[budget.network]["train_step_ms"] / 1e3
    step_ms = r["render_ms"] + r["encoder_ms"] + r["physics_ms"] + dp[budget.network]["ddim_plan_ms"] / cfg.action_horizon
    roll_s = tasks * seeds * encoders * budget.episodes * budget.horizon * step_ms / 1e3
    demo_s = tasks * budget.demos * budget.horizon * (r["render_ms"] + r["physics_ms"]) / 1e3
    return {"budget": budget.name, "tasks": tasks, "seeds": seeds, "episodes": budget.episodes, "epochs": budget.epochs,
            "network": budget.network, "encoders": encoders, "workers": workers,
            "demo_collection_min": round(demo_s / 60, 1), "training_min": round(float(train_s) / workers / 60, 1),
            "rollouts_min": round(roll_s / workers / 60, 1),
            "total_min": round(float(demo_s + (train_s + roll_s) / workers) / 60, 1),
            "note": "rollouts stop at the first success (DP3); this assumes full-length episodes (an upper bound)"}


def env_step_times(env, size: int | None, steps: int, encoder, proprio_dim: int = 0) -> dict:
    """ms per policy step of a suite env with ``reset(seed)`` / ``render(size)`` / ``step(a)`` (DMControl,
    Adroit): render + encode + policy + physics at ``size``, or the state ceiling's (``size=None``: no render,
    no encoder). ``proprio_dim`` entries of the state are appended to the fused features (Adroit's proprio)."""
    state = env.reset(100)
    in_dim = 3 * encoder.embed_dim + proprio_dim if size else len(state)
    pol = BCPolicy(PolicyConfig(in_dim=in_dim, act_dim=env.action_dim)).eval()
    wall = dict.fromkeys(PARTS, 0.0)
    if size:
        env.render(size)  # warm-up
    with torch.no_grad():
        for _ in range(steps):
            t = [time.perf_counter()]
            f = env.render(size) if size else None
            t.append(time.perf_counter())
            e = encoder.forward_features(frames_to_tensor(f[None]))["cls"] if f is not None else None
            t.append(time.perf_counter())
            s_t = torch.as_tensor(state, dtype=torch.float32)[None]
            x = torch.cat([e.repeat(1, 3), s_t[:, :proprio_dim]], 1) if e is not None else s_t
            a = pol(x)[0].numpy()
            t.append(time.perf_counter())
            state, _, done, _ = env.step(a)
            if done:
                state = env.reset(101)
            t.append(time.perf_counter())
            for k, a0, a1 in zip(PARTS, t[:-1], t[1:]):
                wall[k] += a1 - a0
    out = {f"{k}_ms": round(1e3 * v / steps, 3) for k, v in wall.items()}
    out["total_ms"] = round(sum(out.values()), 3)
    return out


def dmc_step_times(size: int | None, steps: int, encoder, task: str = "walker-walk") -> dict:
    """ms per DMControl policy step (action repeat 2): camera 0 (:func:`env_step_times`)."""
    from spa_lite.embodied.dmc import DMCEnv

    with DMCEnv(task) as env:
        return env_step_times(env, size, steps, encoder)


def adroit_step_times(size: int | None, steps: int, encoder, task: str) -> dict:
    """ms per Adroit step (frame skip 5): ``vil_camera`` + encoder + policy on features ⊕ proprio + physics."""
    from spa_lite.embodied.adroit import ADROIT_TASKS, AdroitEnv

    with AdroitEnv(task) as env:
        return env_step_times(env, size, steps, encoder, ADROIT_TASKS[task].proprio_dim)


# CortexBench's Adroit protocol (docs/notes/cortexbench_issue14.md §3) and a CPU-sized one like the other
# suites' `default` (25 demos, 10 episodes): what a full evaluation would cost once experts exist.
DART_ATTEMPTS_PER_DEMO = 2.76  # relocate's DART demos: 276 episodes for the 100 successful ones kept (measured)


def adroit_projection(name: str, per_task: dict, encoders: int, workers: int, in_dims: dict) -> dict:
    """Minutes of an Adroit budget (``adroit_eval.ADROIT_BUDGETS``: demos, episodes, seeds, epochs and evaluation
    period) for ``encoders`` + the state ceiling, over both tasks (pen's expert: the shipped SAC actor);
    each kept demo costs :data:`DART_ATTEMPTS_PER_DEMO` expert episodes (the scripted expert's IK not counted)."""
    from spa_lite.embodied.adroit import ADROIT_TASKS
    from spa_lite.embodied.adroit_eval import ADROIT_BUDGETS

    b = ADROIT_BUDGETS[name]
    seeds = len(b.seeds)
    evals = (b.epochs // b.eval_every) if b.eval_every else 1
    demo_s = roll_s = bc_s = 0.0
    for task, r in per_task.items():
        h = ADROIT_TASKS[task].horizon
        demo_s += DART_ATTEMPTS_PER_DEMO * b.demos * h * (r["pix"]["render_ms"] + r["pix"]["physics_ms"]) / 1e3
        trials = seeds * b.episodes * h * evals
        roll_s += (encoders * trials * r["pix"]["total_ms"] + trials * r["state"]["total_ms"]) / 1e3 / workers
        bc_s += (encoders + 1) * np.ceil(seeds / workers) * bc_seconds(b.demos, h, in_dims[task], b.epochs)
    return {"budget": name, "tasks": len(per_task), "demos": b.demos, "episodes": b.episodes, "seeds": seeds,
            "epochs": b.epochs, "evaluations": evals, "encoders": encoders, "ceiling": True, "workers": workers,
            "demo_collection_min": round(demo_s / 60, 1), "bc_training_min": round(float(bc_s) / 60, 1),
            "rollouts_min": round(roll_s / 60, 1), "total_min": round(float(demo_s + roll_s + bc_s) / 60, 1),
            "note": "both tasks; the experts' own compute is not counted (relocate: scripted IK; pen: its SAC actor)"}


def trifinger_step_times(size: int | None, steps: int, encoder, task: str) -> dict:
    """ms per TriFinger policy step (100 simulation steps of the impedance controller): camera60 + encoder +
    CortexBench's 2000x2000 MLP on [CLS] ⊕ fingertips (⊕ the goal frame's [CLS]) + physics; ``size=None``: the
    state ceiling's step. The move episode's goal frame (an expert run) is timed apart: ``goal_frame_ms``."""
    from spa_lite.embodied.cortexbench_eval import get_suite
    from spa_lite.embodied.trifinger import PROPRIO_DIM, TriFingerEnv, goal_frame

    bc = get_suite("trifinger").bc
    with TriFingerEnv(task) as env:
        state = env.reset(100)
        goal = env.task.goal_conditioned
        in_dim = (encoder.embed_dim * (2 if goal else 1) + PROPRIO_DIM) if size else len(state)
        pol = BCPolicy(PolicyConfig(in_dim=in_dim, act_dim=env.task.act_dim, hidden=bc["hidden"],
                                    layers=bc["layers"], batchnorm=False, last_layer_scale=1.0)).eval()
        wall = dict.fromkeys(PARTS, 0.0)
        g_ms = 0.0
        if size:
            env.render(size)  # warm-up
            if goal:
                t0 = time.perf_counter()
                goal_frame(env, 100, size)
                g_ms = 1e3 * (time.perf_counter() - t0)
        with torch.no_grad():
            g = encoder.forward_features(frames_to_tensor(env.render(size)[None]))["cls"] if size and goal else None
            for _ in range(steps):
                t = [time.perf_counter()]
                f = env.render(size) if size else None
                t.append(time.perf_counter())
                e = encoder.forward_features(frames_to_tensor(f[None]))["cls"] if f is not None else None
                t.append(time.perf_counter())
                s_t = torch.as_tensor(state, dtype=torch.float32)[None]
                x = torch.cat([e, s_t[:, :PROPRIO_DIM]] + ([g] if g is not None else []), 1) if e is not None else s_t
                a = np.clip(pol(x)[0].numpy(), -1, 1)
                t.append(time.perf_counter())
                state, _, done, _ = env.step(a)
                if done:
                    state = env.reset(101)
                t.append(time.perf_counter())
                for k, a0, a1 in zip(PARTS, t[:-1], t[1:]):
                    wall[k] += a1 - a0
    out = {f"{k}_ms": round(1e3 * v / steps, 3) for k, v in wall.items()}
    out["total_ms"] = round(sum(out.values()), 3)
    out["goal_frame_ms"] = round(g_ms, 1)
    out["in_dim"] = in_dim
    return out


def trifinger_projection(budget, per_task: dict, encoders: int, workers: int) -> dict:
    """Minutes of a TriFinger budget for ``encoders`` pixel encoders + the state ceiling (the scripted experts'
    demos included: their steps cost a render + physics); the BC trainings measured with the suite's policy."""
    from spa_lite.embodied.cortexbench_eval import get_suite
    from spa_lite.embodied.trifinger import TRIFINGER_TASKS

    suite = get_suite("trifinger")
    seeds = len(budget.seeds)
    demo_s = roll_s = bc_s = 0.0
    bc = {k: v for k, v in suite.bc.items()}
    for task in budget.tasks:
        t, r = TRIFINGER_TASKS[task], per_task[task]
        h = t.horizon
        epochs = budget.epochs or t.bc_epochs
        every = t.eval_every if budget.eval_every is None else budget.eval_every
        evals = (epochs // every) if every else 1
        demo_s += budget.demos * h * (r["pix"]["render_ms"] + r["pix"]["physics_ms"]) / 1e3
        trials = seeds * budget.episodes * evals
        per_ep_pix = h * r["pix"]["total_ms"] + r["pix"]["goal_frame_ms"]
        roll_s += (encoders * trials * per_ep_pix + trials * h * r["state"]["total_ms"]) / 1e3 / workers
        for in_dim in [r["pix"]["in_dim"]] * encoders + [r["state"]["in_dim"]]:
            bc_s += np.ceil(seeds / workers) * bc_seconds(budget.demos, h, in_dim, epochs, t.act_dim, batch_size=32,
                                                          lr=1e-4, **bc)
    return {"budget": budget.name, "tasks": len(budget.tasks), "demos": budget.demos, "seeds": seeds,
            "episodes": budget.episodes, "encoders": encoders, "ceiling": True, "workers": workers,
            "demo_collection_min": round(demo_s / 60, 1), "bc_training_min": round(float(bc_s) / 60, 1),
            "rollouts_min": round(roll_s / 60, 1), "total_min": round(float(demo_s + roll_s + bc_s) / 60, 1)}


def dmc_projection(budget, pix: dict, state: dict, encoders: int, workers: int, in_dim: int) -> dict:
    """Minutes of a DMControl budget for ``encoders`` pixel encoders + the state ceiling (demos already cached)."""
    from spa_lite.embodied.dmc import HORIZON

    tasks, seeds = len(budget.tasks), len(budget.seeds)
    demo_s = tasks * budget.demos * HORIZON * (pix["render_ms"] + pix["physics_ms"] + pix["policy_ms"]) / 1e3
    evals = (budget.epochs // budget.eval_every) if budget.eval_every else 1
    trials = tasks * seeds * budget.episodes * HORIZON * evals
    roll_s = (encoders * trials * pix["total_ms"] + trials * state["total_ms"]) / 1e3 / workers
    bc_one = bc_seconds(budget.demos, HORIZON, in_dim, budget.epochs)
    bc_s = tasks * (encoders + 1) * np.ceil(seeds / workers) * bc_one
    return {"budget": budget.name, "tasks": tasks, "demos": budget.demos, "seeds": seeds, "episodes": budget.episodes,
            "evaluations": evals, "horizon": HORIZON, "encoders": encoders, "ceiling": True, "workers": workers,
            "demo_collection_min": round(demo_s / 60, 1), "bc_training_min": round(float(bc_s) / 60, 1),
            "rollouts_min": round(roll_s / 60, 1), "total_min": round(float(demo_s + roll_s + bc_s) / 60, 1)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--sizes", default="64,96,112,128", help="render sizes to time")
    ap.add_argument("--encoders", type=int, default=3, help="pixel encoders in the projection (+ the state ceiling)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--suites", default="metaworld,kitchen,dp,dmc,adroit,trifinger",
                    help="which benchmarks to time (metaworld,kitchen,dp,dmc,adroit,trifinger); with metaworld, dmc, "
                         "adroit and trifinger also the projected time of a VC-1 evaluation over its 14 tasks")
    a = ap.parse_args()
    suites = set(a.suites.split(","))
    torch.set_num_threads(1)
    enc = load_encoder("random:tiny")
    sizes = [int(s) for s in a.sizes.split(",")]
    out = {"steps": a.steps, "encoder": "random:tiny", "per_step": {}, "projection": {}}
    if "metaworld" in suites:
        out["per_step"]["state"] = state = step_times(None, a.steps, enc)
        print("state", state)
        for size in sizes:
            out["per_step"][f"{size}px"] = step_times(size, a.steps, enc)
            print(size, "px", out["per_step"][f"{size}px"])
        out["bc_s"] = {}
        for b in BUDGETS.values():
            if b.name == "smoke":
                continue
            bc_pix = bc_seconds(b.demos, b.horizon, 3 * enc.embed_dim + 4, b.epochs)
            bc_state = bc_seconds(b.demos, b.horizon, 39, b.epochs)
            out["bc_s"][b.name] = {"pixels": round(bc_pix, 1), "state": round(bc_state, 1)}
            for size in sizes[:1]:
                p = projection(b, out["per_step"][f"{size}px"], state, a.encoders, a.workers, bc_pix, bc_state)
                out["projection"][f"{b.name}@{size}px"] = p
                print(p)
        # issue 30: `default` at CortexBench's 25 demos, and with its running max (every 5 of 100 epochs)
        d = BUDGETS["default"]
        cb = Budget("default, CortexBench's 25 demos", demos=25, episodes=d.episodes, seeds=d.seeds,
                    epochs=d.epochs, horizon=d.horizon)
        bc_pix = bc_seconds(cb.demos, cb.horizon, 3 * enc.embed_dim + 4, cb.epochs)
        bc_state = bc_seconds(cb.demos, cb.horizon, 39, cb.epochs)
        r0 = out["per_step"][f"{sizes[0]}px"]
        for key, evals in (("default-25demos", 1), ("default-25demos-runningmax", cb.epochs // 5)):
            out["projection"][f"{key}@{sizes[0]}px"] = p = projection(cb, r0, state, a.encoders, a.workers, bc_pix,
                                                                       bc_state, evals=evals)
            print(key, p)
    if "kitchen" in suites:
        from spa_lite.embodied.kitchen_eval import KITCHEN_BUDGETS

        k = out["kitchen"] = {"per_step": {}, "projection": {}}
        k["per_step"]["64px"] = kpix = kitchen_step_times(64, a.steps, enc)
        k["per_step"]["state"] = kstate = kitchen_step_times(None, a.steps, enc, mode="state")
        k["per_step"]["blind"] = kitchen_step_times(None, a.steps, enc, mode="proprio")
        print("kitchen", k["per_step"])
        for b in KITCHEN_BUDGETS.values():
            k["projection"][f"{b.name}@64px"] = p = kitchen_projection(b, kpix, kstate, a.encoders, a.workers,
                                                                              enc.embed_dim + 9)
            print(p)
    if "dmc" in suites:
        from spa_lite.embodied.dmc_eval import DMC_BUDGETS

        m = out["dmc"] = {"per_step": {}, "projection": {}}
        m["per_step"]["64px"] = mpix = dmc_step_times(64, a.steps, enc)
        m["per_step"]["state"] = mstate = dmc_step_times(None, a.steps, enc)
        print("dmc", m["per_step"])
        d = DMC_BUDGETS["default"]
        variants = {"default-100demos": Budget("default, CortexBench's 100 demos", **{**d.config(), "demos": 100}),
                    "default-100demos-runningmax": Budget("default, 100 demos, running max every 5 epochs",
                                                          **{**d.config(), "demos": 100, "eval_every": 5,
                                                             "score": "max"})}
        for key, b in {**{b.name: b for b in DMC_BUDGETS.values()}, **variants}.items():
            m["projection"][f"{key}@64px"] = p = dmc_projection(b, mpix, mstate, a.encoders, a.workers,
                                                               3 * enc.embed_dim)
            print(key, p)
    if "adroit" in suites:
        from spa_lite.embodied.adroit import ADROIT_TASKS

        ad = out["adroit"] = {"per_step": {}, "projection": {}}
        per_task = {}
        for task, t in ADROIT_TASKS.items():
            per_task[task] = {"pix": adroit_step_times(64, a.steps, enc, task),
                              "state": adroit_step_times(None, a.steps, enc, task)}
            ad["per_step"][f"{task}@64px"], ad["per_step"][f"{task}@state"] = per_task[task]["pix"], per_task[task]["state"]
        print("adroit", ad["per_step"])
        dims = {task: 3 * enc.embed_dim + t.proprio_dim for task, t in ADROIT_TASKS.items()}
        for name in ("default", "paper"):
            ad["projection"][f"{name}@64px"] = p = adroit_projection(name, per_task, a.encoders, a.workers, dims)
            print(p)
    if "trifinger" in suites:
        from spa_lite.embodied.trifinger import TRIFINGER_TASKS
        from spa_lite.embodied.trifinger_eval import TRIFINGER_BUDGETS

        tf = out["trifinger"] = {"per_step": {}, "projection": {}}
        per_task = {}
        for task in TRIFINGER_TASKS:
            per_task[task] = {"pix": trifinger_step_times(64, a.steps, enc, task),
                              "state": trifinger_step_times(None, a.steps, enc, task)}
            tf["per_step"][f"{task}@64px"], tf["per_step"][f"{task}@state"] = per_task[task]["pix"], per_task[task]["state"]
        print("trifinger", tf["per_step"])
        for b in TRIFINGER_BUDGETS.values():
            if b.name != "smoke":
                tf["projection"][f"{b.name}@64px"] = p = trifinger_projection(b, per_task, a.encoders, a.workers)
                print(p)
    if {"metaworld", "dmc", "adroit", "trifinger"} <= suites:
        vc = out["vc1"] = {}
        for name in ("default", "paper"):
            parts = {"metaworld": out["projection"][f"{name}@{sizes[0]}px"]["total_min"],
                     "dmc": out["dmc"]["projection"][f"{name}@64px"]["total_min"],
                     "adroit": out["adroit"]["projection"][f"{name}@64px"]["total_min"],
                     "trifinger": out["trifinger"]["projection"][f"{name}@64px"]["total_min"]}
            vc[name] = {"minutes": parts, "total_min": round(sum(parts.values()), 1), "tasks": 14,
                        "missing": "the experts' own compute not counted (relocate's scripted IK, pen's SAC "
                                   "actor; training the experts is a one-off, on their cards)"}
            print("vc1", name, vc[name])
    if "dp" in suites:
        from spa_lite.embodied.diffusion import DP_BUDGETS

        d = out["diffusion"] = {"costs": dp_costs(enc), "projection": {}}
        print("diffusion", d["costs"])
        r64 = out["per_step"].get("64px") or step_times(64, a.steps, enc)
        for b in DP_BUDGETS.values():
            d["projection"][f"{b.name}@64px"] = p = dp_projection(b, r64, d["costs"], a.encoders, a.workers)
            print(p)
    out["environment"] = environment_info()
    atomic_write_json("results/bench/embodied.json", out)


if __name__ == "__main__":
    main()
