"""State-based RL experts, trained once and shipped: stable-baselines3 SAC on DMControl and Adroit's pen.

    python -m spa_lite.embodied.experts train    --suite dmc --task reacher-easy [--steps 60000]
    python -m spa_lite.embodied.experts train    --suite adroit --task pen
    python -m spa_lite.embodied.experts ship     --suite dmc --task reacher-easy   # a (partial) run → data/
    python -m spa_lite.embodied.experts evaluate --suite dmc --task reacher-easy [--episodes 20]
    python -m spa_lite.embodied.experts list
    python -m spa_lite.embodied.experts distill  --suite adroit --task relocate   # DAgger: a learnable relocate expert
    python -m spa_lite.embodied.experts compare  --suite adroit --task pen --out data/reported/experts_pen_v1 \
        --against data/experts --episodes 50                                      # two experts, the same starts

CortexBench's DMC demonstrations came from DDPG experts (URLB) that cannot be downloaded, so the kit
trains its own on the flat state (:class:`spa_lite.embodied.dmc.DMCEnv`, action repeat 2, 500 policy
steps, return on dm_control's 0–1000 scale). ``train`` runs SAC (stable-baselines3 defaults, actor and
critics [256, 256], except ``train_freq=2`` — one gradient step every 2 env steps: on this 2-core
machine the gradient step is the whole cost and env steps are nearly free — and an initial entropy
temperature of 0.1; :data:`SAC_PARAMS`) with a fixed seed, one
torch thread, a progress bar, and every ``--eval-every`` steps: a 5-episode deterministic evaluation
(the learning curve, ``curve.csv``) and an atomic checkpoint (model + replay buffer + counters) under
``results/experts/dmc/<task>/``, so a killed run resumes where its last checkpoint was (a resumed
run is not bit-identical to an uninterrupted one: the interrupted episode is cut).

Shipped per task under ``data/experts/dmc/<task>/`` (``ship``, also done at the end of ``train``):
``actor.pt`` (the deterministic actor's weights only — the mean head of SB3's squashed-Gaussian actor —
loaded by :func:`load_expert` without SB3), ``card.json`` (training parameters, steps, CPU seconds,
the evaluation return over ``--episodes`` (≥ 20) seeded episodes with its std, environment versions),
``curve.csv`` and ``curve.png``.

Adroit (``--suite adroit``, pen): the same SAC on :func:`spa_lite.embodied.adroit.make_gym_env` — the 45-D
state, v1's dense reward, the episode *terminated* when the pen drops (pen-v0's ``done``) and truncated at the
protocol's 100 steps. Its curve and card add the success rate by CortexBench's rule (goal held > 20 steps),
the number the protocol scores.
"""
from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Annotated, Any, Callable, Union

import numpy as np
import tyro

from spa_lite.embodied.distill import DaggerSettings, distill, ship_distilled
from spa_lite.embodied.lookahead import Lookahead, LookaheadExpert
# the shipped experts' folder, their actor (read by the suites too) and the seeds of every card, re-exported
from spa_lite.embodied.expert_actor import (CURVE_SEED_BASE, DEFAULT_OUT, EVAL_SEED_BASE,  # noqa: F401
                                            MIN_SHIP_EPISODES, ExpertActor, load_actor, run_policy)
from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_json
from spa_lite.utils.validate import check_choice, check_range

SUITES = ("dmc", "adroit")
DEFAULT_WORK = Path("results/experts")
TRAIN_SEED_BASE = 3_000_000  # training episodes: 3e6 + 10_000 · seed + i
CURVE_EPISODES = 5
# Adroit's curve uses 20 episodes: pen's success depends so much on the target that 5 fixed starts mislead (the pen
# run's 5 starts stayed at 0 % while 20 other starts gave 35 % at 275k steps); rows record their episode count
CURVE_EPISODES_SUITE = {"adroit": 20}

# stable-baselines3 SAC settings: its defaults except
#   train_freq=2 (one gradient step per 2 env steps: the gradient step is the whole cost here),
#   ent_coef="auto_0.1" (the entropy temperature is still learned, from 0.1 instead of SB3's 1.0: pytorch_sac's
#     init_temperature for DMC, whose per-step rewards are at most 1 — at 1.0 the entropy term swamps them early),
#   buffer_size 300k (never full in our budgets, so the same as the 1M default, at a third of the checkpoint size);
# net_arch stated explicitly. (reacher-easy's expert was trained with ent_coef="auto", SB3's default: its card says so.)
SAC_PARAMS = dict(learning_rate=3e-4, buffer_size=300_000, learning_starts=5_000, batch_size=256, tau=0.005,
                  gamma=0.99, train_freq=2, gradient_steps=1, ent_coef="auto_0.1")
NET_ARCH = [256, 256]

# policy steps (= 2 dm_control steps each) each task is trained to by default: the shipped experts' budgets
# (trained here in resumed segments, e.g. 30k → 55k → 80k; each card says how many resumes)
DEFAULT_STEPS = {"reacher-easy": 300_000, "walker-stand": 80_000, "finger-spin": 400_000,
                 "cheetah-run": 600_000, "walker-walk": 150_000, "pen": 350_000}


@dataclass(frozen=True)
class ExpertSuite:
    """What training, evaluating and shipping a SAC expert needs to know about one suite (issue 28: one entry
    here, not a branch per suite in every function)."""

    name: str
    tasks: dict  # name → the suite's task record
    resolve: Callable[[str], Any]  # a name → its task (raises listing the valid ones)
    make_gym_env: Callable[..., Any]  # (task, seed=) → the gymnasium env SAC trains on
    make_env: Callable[..., Any]  # (task, horizon) → the protocol's env the evaluation runs
    env_fields: Callable[[Any, dict, dict], dict]  # (task, actor meta, run meta) → the card's env fields
    curve_episodes: int  # episodes a learning-curve point averages
    xlabel: str
    ylabel: str  # may hold {episodes}
    figsize: tuple = (5, 3.4)
    ylim: tuple | None = None
    curve_counts_episodes: bool = False  # the curve has an episodes column (its evaluation size changed once)
    success_label: str = "success %"  # the curve's success axis (suites whose tasks score success)
    lookahead: Callable[[str], Any] = lambda task: None  # a task name → the search its demo expert runs, or None


def _dmc_suite() -> ExpertSuite:
    from spa_lite.embodied import dmc

    def env_fields(t, ameta, meta):
        return {"state": "dm_control observation dict, flattened in its order (spa_lite.embodied.dmc.flat_observation)",
                "action_repeat": dmc.ACTION_REPEAT, "horizon": dmc.HORIZON, "camera_id": dmc.CAMERA_ID,
                "env_steps_dm_control": int(meta["steps"]) * dmc.ACTION_REPEAT}

    return ExpertSuite("dmc", dmc.DMC_TASKS, dmc.resolve_dmc_task, dmc.make_gym_env,
                       lambda task, horizon: dmc.DMCEnv(task, horizon=horizon or dmc.HORIZON), env_fields,
                       CURVE_EPISODES, "policy steps (action repeat 2: ×2 dm_control steps)",
                       "evaluation return ({episodes} episodes, 0–1000)", ylim=(0, 1000),
                       lookahead=dmc.expert_lookahead)


def _adroit_suite() -> ExpertSuite:
    from spa_lite.embodied import adroit

    def env_fields(t, ameta, meta):
        return {"gym_id": t.gym_id, "state": f"gymnasium-robotics {t.gym_id} observation ({ameta['state_dim']}-D), "
                f"float32", "reward": "v1 dense reward and time structure in training (a drop costs -5 a step, never "
                                      "terminates); the evaluation ends an episode at the drop (v0)",
                "horizon": t.horizon, "camera": adroit.CAMERA, "success_rule": f"goal held > {t.success_steps} steps"}

    return ExpertSuite("adroit", adroit.ADROIT_TASKS, adroit.resolve_adroit_task, adroit.make_gym_env,
                       lambda task, horizon: adroit.AdroitEnv(task, horizon=horizon), env_fields,
                       CURVE_EPISODES_SUITE["adroit"], "policy steps (frame skip 5)",
                       "evaluation return ({episodes} episodes a point, v1 dense)", figsize=(6.4, 3.8),
                       curve_counts_episodes=True, success_label="success % (goal held > 20 steps)",
                       lookahead=adroit.expert_lookahead)


EXPERT_SUITES: dict[str, Callable[[], ExpertSuite]] = {"dmc": _dmc_suite, "adroit": _adroit_suite}


def expert_suite(suite: str) -> ExpertSuite:
    check_choice("suite", suite, SUITES)
    return EXPERT_SUITES[suite]()


def _tasks(suite: str):
    return expert_suite(suite).tasks


def _resolve(suite: str, task: str):
    return expert_suite(suite).resolve(task)


def _suite_of(task) -> str:
    """The suite a task name belongs to (task names do not collide across suites)."""
    for suite in SUITES:
        try:
            _resolve(suite, task)
            return suite
        except ValueError:
            pass
    raise ValueError(f"task={task!r} is not a task of any expert suite {list(SUITES)}")


def work_dir(suite: str, task: str, work=DEFAULT_WORK) -> Path:
    return Path(work) / suite / _resolve(suite, task).name


def expert_dir(suite: str, task: str, out=DEFAULT_OUT) -> Path:
    return Path(out) / suite / _resolve(suite, task).name


# ----------------------------------------------------------------------------- the shipped policy

def load_expert(suite: str, task: str, out=DEFAULT_OUT) -> ExpertActor:
    """The shipped expert of ``task`` (``data/experts/<suite>/<task>/actor.pt``)."""
    return load_actor(suite, _resolve(suite, task).name, out)


def read_card(suite: str, task: str, out=DEFAULT_OUT) -> dict:
    from spa_lite.utils.io import read_json

    return read_json(expert_dir(suite, task, out) / "card.json")


def evaluate_policy(policy, task, episodes: int = 20, seed_base: int = EVAL_SEED_BASE, horizon: int | None = None,
                    progress: bool = True) -> np.ndarray:
    """Returns of ``policy`` (state → action) over ``episodes`` episodes seeded ``seed_base + k``."""
    return evaluate_episodes(policy, task, episodes, seed_base, horizon, progress)["returns"]


def evaluate_episodes(policy, task, episodes: int = 20, seed_base: int = EVAL_SEED_BASE, horizon: int | None = None,
                      progress: bool = True) -> dict:
    """``returns`` (float [episodes]) and, for Adroit, ``success`` (bool [episodes], CortexBench's rule) and
    ``dropped`` of ``policy`` (state → action) over episodes seeded ``seed_base + k``."""
    check_range("episodes", episodes, 1, integer=True)
    env = expert_suite(_suite_of(task)).make_env(task, horizon)
    with env:
        return run_policy(env, policy, range(seed_base, seed_base + episodes), progress, f"evaluate {env.task.name}")


# ----------------------------------------------------------------------------- training

def _atomic_save(save_fn, path: Path) -> None:
    """``save_fn(tmp)`` then rename onto ``path`` (SB3's savers take a path)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        save_fn(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _new_sac(env, seed: int):
    from stable_baselines3 import SAC

    return SAC("MlpPolicy", env, policy_kwargs=dict(net_arch=list(NET_ARCH)), seed=seed, device="cpu", verbose=0,
               **SAC_PARAMS)


def _load_sac(model_p: Path, env, seed: int, steps: int):
    """The SAC checkpoint ``model_p`` without unpickling anything: SB3's ``SAC.load`` rebuilds its
    attributes with cloudpickle (code a file can carry), so the model is built afresh with the kit's own
    hyper-parameters and only the tensors are read (``set_parameters``: ``torch.load(weights_only=True)``
    of the policy, optimisers and entropy coefficient). The step count comes from ``meta.json``."""
    from stable_baselines3.common.save_util import load_from_zip_file, recursive_setattr

    from spa_lite.utils.io import load_error_reason

    model = _new_sac(env, seed)
    try:  # load_data=False: the cloudpickled attributes are never read
        _, params, variables = load_from_zip_file(str(model_p), device="cpu", load_data=False)
        model.set_parameters(params, exact_match=True, device="cpu")
    except Exception as e:  # a pickle naming other objects, a wrong layout
        raise ValueError(f"SAC checkpoint={str(model_p)!r} is refused or unreadable (tensors only are read, "
                         f"spa-lite never runs code from a file): {load_error_reason(e)}") from e
    for name, value in (variables or {}).items():  # the entropy coefficient, as SAC.load restores it
        if value is not None:
            recursive_setattr(model, f"{name}.data", value.data)
    model.num_timesteps = int(steps)
    model._num_timesteps_at_start = int(steps)
    return model


_BUFFER_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def _save_replay(model, path: Path) -> None:
    """The replay buffer as plain arrays (npz, no pickle), filled part only."""
    from spa_lite.utils.io import atomic_path

    buf = model.replay_buffer
    n = buf.buffer_size if buf.full else buf.pos
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, pos=np.int64(buf.pos), full=np.bool_(buf.full),
                 **{k: getattr(buf, k)[:n] for k in _BUFFER_FIELDS if getattr(buf, k, None) is not None})


def _load_replay(model, path: Path) -> None:
    buf = model.replay_buffer
    try:
        with np.load(path, allow_pickle=False) as z:
            n = len(z["actions"])
            for k in _BUFFER_FIELDS:
                if k in z.files:
                    getattr(buf, k)[:n] = z[k]
            buf.pos, buf.full = int(z["pos"]), bool(z["full"])
    except (OSError, ValueError, KeyError) as e:
        raise ValueError(f"replay buffer={str(path)!r} cannot be read (an npz of arrays, no pickle): {e}") from e


def _sb3_actor(model, suite: str, task, steps: int) -> tuple[dict, dict]:
    pol = model.policy.actor
    state = {k: v.detach().clone() for k, v in pol.state_dict().items() if k.startswith(("latent_pi.", "mu."))}
    meta = {"suite": suite, "task": task.name, "state_dim": int(model.observation_space.shape[0]),
            "action_dim": int(model.action_space.shape[0]), "net_arch": list(NET_ARCH), "steps": int(steps),
            "squash": "tanh"}
    return state, meta


def _curve_figure(curve, path: Path, title: str, suite: str = "dmc", segments=()) -> None:
    """The learning curve; ``segments``: the run's recorded SAC changes (``meta["segments"]``), each marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec = expert_suite(suite)
    fig, ax = plt.subplots(figsize=spec.figsize)
    x, m, s = curve["step"].to_numpy(), curve["return_mean"].to_numpy(), curve["return_std"].to_numpy()
    ax.plot(x, m, marker="o", ms=3, label="return")
    ax.fill_between(x, m - s, m + s, alpha=0.25)
    ax.set_xlabel(spec.xlabel)
    n_ep = sorted(set(curve["episodes"].dropna().astype(int))) if "episodes" in curve else [spec.curve_episodes]
    ax.set_ylabel(spec.ylabel.format(episodes=" or ".join(map(str, n_ep))), fontsize=8 if len(n_ep) > 1 else None)
    ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v / 1000:.0f}k"))
    if spec.ylim is not None:
        ax.set_ylim(*spec.ylim)
    if "episodes" in curve and curve["episodes"].nunique() > 1:  # the evaluation changed size: mark where
        ep = curve["episodes"].to_numpy()
        for i in range(1, len(ep)):
            if ep[i] != ep[i - 1]:
                ax.axvline((x[i] + x[i - 1]) / 2, color="0.5", ls=":", lw=1)
                ax.text((x[i] + x[i - 1]) / 2, ax.get_ylim()[1], f" {ep[i - 1]} → {ep[i]} starts", fontsize=7,
                        va="top", color="0.35")
    for seg in segments or ():
        ax.axvline(seg["from_step"], color="#8e44ad", ls="--", lw=1)
        ax.text(seg["from_step"], ax.get_ylim()[0], f" {seg['gradient_steps']} gradient steps / {SAC_PARAMS['train_freq']} "
                f"env steps from here", fontsize=7, va="bottom", color="#8e44ad", rotation=90)
    if "success_rate" in curve:
        ax2 = ax.twinx()
        ax2.plot(x, 100 * curve["success_rate"].to_numpy(), color="#c0392b", marker="s", ms=3, label="success")
        ax2.set_ylabel(spec.success_label, color="#c0392b")
        ax2.set_ylim(-3, 103)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    from spa_lite.utils.io import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def train(suite: str, task: str, steps: int | None = None, seed: int = 0, eval_every: int = 10_000,
          work=DEFAULT_WORK, out=DEFAULT_OUT, ship_episodes: int = MIN_SHIP_EPISODES, progress: bool = True,
          gradient_steps: int | None = None) -> dict:
    """Train (or resume) the SAC expert of ``task`` up to ``steps`` policy steps; then :func:`ship` it.

    ``gradient_steps``: SAC gradient steps per ``train_freq`` env steps from this segment on (None: the run's own,
    :data:`SAC_PARAMS` or the last recorded change); a change is recorded in ``meta["segments"]`` (and the card)
    with the step it starts at, and a later resume keeps it."""
    import pandas as pd
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    from spa_lite.utils.io import atomic_write_csv, atomic_write_json, read_json
    from spa_lite.utils.progress import progress as tqdm

    t = _resolve(suite, task)
    steps = DEFAULT_STEPS[t.name] if steps is None else steps
    check_range("steps", steps, 1, integer=True)
    check_range("seed", seed, 0, integer=True)
    check_range("eval_every", eval_every, 1, integer=True)
    check_range("ship_episodes", ship_episodes, MIN_SHIP_EPISODES, integer=True)
    if gradient_steps is not None:
        check_range("gradient_steps", gradient_steps, 1, 16, integer=True)
    torch.set_num_threads(1)
    wd = work_dir(suite, t.name, work)
    wd.mkdir(parents=True, exist_ok=True)
    model_p, buf_p, meta_p, curve_p = wd / "model.zip", wd / "replay.npz", wd / "meta.json", wd / "curve.csv"
    if (wd / "replay.pkl").exists() and not buf_p.exists():
        raise ValueError(f"work={str(work)!r}: {wd / 'replay.pkl'} is a pickled replay buffer, which spa-lite no "
                         f"longer reads (a pickle can run code); allowed: delete it to resume with an empty buffer, "
                         f"or move {wd} away to start afresh")
    env = expert_suite(suite).make_gym_env(t.name, seed=TRAIN_SEED_BASE + 10_000 * seed)
    if model_p.exists() and meta_p.exists():
        meta = read_json(meta_p)
        if meta["seed"] != seed:
            raise ValueError(f"seed={seed} differs from the checkpoint's seed={meta['seed']} in {wd}; "
                             f"allowed: {meta['seed']} (or move {wd} away to start afresh)")
        model = _load_sac(model_p, env, seed, meta["steps"])
        if buf_p.exists():
            _load_replay(model, buf_p)
        env._next_seed = meta["next_episode_seed"]
        curve = pd.read_csv(curve_p) if curve_p.exists() else pd.DataFrame()
        resumed = True
    else:
        model = _new_sac(env, seed)
        meta = {"suite": suite, "task": t.name, "seed": seed, "steps": 0, "cpu_s": 0.0, "wall_s": 0.0,
                "next_episode_seed": env._next_seed, "sac": dict(SAC_PARAMS), "net_arch": list(NET_ARCH),
                "resumes": 0}
        curve = pd.DataFrame()
        resumed = False
    done = int(model.num_timesteps)
    if resumed:
        meta["resumes"] += 1
    segments = meta.setdefault("segments", [])
    current = segments[-1]["gradient_steps"] if segments else meta["sac"]["gradient_steps"]
    if gradient_steps is not None and gradient_steps != current:
        segments.append({"from_step": done, "gradient_steps": int(gradient_steps)})
        current = gradient_steps
    model.gradient_steps = int(current)
    cpu0, wall0, base_cpu, base_wall = time.process_time(), time.time(), meta["cpu_s"], meta["wall_s"]

    def checkpoint(model) -> None:
        nonlocal curve
        n_curve = expert_suite(suite).curve_episodes
        ev = evaluate_episodes(lambda s: model.predict(s, deterministic=True)[0], t.name, n_curve,
                               CURVE_SEED_BASE, progress=False)
        rets = ev["returns"]
        n = int(model.num_timesteps)
        meta.update(steps=n, cpu_s=base_cpu + time.process_time() - cpu0, wall_s=base_wall + time.time() - wall0,
                    next_episode_seed=env._next_seed)
        row = {"step": n, "return_mean": float(rets.mean()), "return_std": float(rets.std()),
               "cpu_s": round(meta["cpu_s"], 1), "wall_s": round(meta["wall_s"], 1)}
        if expert_suite(suite).curve_counts_episodes:
            row["episodes"] = n_curve
        if "success" in ev:
            row.update(success_rate=float(ev["success"].mean()), drop_rate=float(ev["dropped"].mean()))
        curve = pd.concat([curve, pd.DataFrame([row])], ignore_index=True)
        curve = curve.drop_duplicates("step", keep="last").sort_values("step").reset_index(drop=True)
        _atomic_save(model.save, model_p)
        _save_replay(model, buf_p)
        atomic_write_csv(curve_p, curve)
        atomic_write_json(meta_p, meta)  # last: the counters never run ahead of the model they describe
        _curve_figure(curve, wd / "curve.png", f"SAC expert, {suite} {t.name}", suite, meta.get("segments"))
        extra = f", success {row['success_rate']:.0%}, dropped {row['drop_rate']:.0%}" if "success_rate" in row else ""
        print(f"[experts] {t.name} step {n}: return {rets.mean():.1f} ± {rets.std():.1f}{extra} "
              f"(cpu {meta['cpu_s']:.0f} s)", flush=True)

    class Callback(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.bar = tqdm(total=steps, initial=done, desc=f"SAC {t.name}", disable=not progress, unit="step")

        def _on_step(self) -> bool:
            self.bar.update(1)
            if self.num_timesteps % eval_every == 0:
                checkpoint(self.model)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    if done < steps:
        model.learn(total_timesteps=steps - done, callback=Callback(), reset_num_timesteps=False, progress_bar=False)
        if int(model.num_timesteps) % eval_every:
            checkpoint(model)
    env.close()
    return ship(suite, t.name, work=work, out=out, episodes=ship_episodes, progress=progress)


def ship(suite: str, task: str, work=DEFAULT_WORK, out=DEFAULT_OUT, episodes: int = MIN_SHIP_EPISODES,
         progress: bool = True) -> dict:
    """Copy the last checkpoint's actor to ``data/experts/<suite>/<task>/`` with its evaluation card."""
    import pandas as pd
    import torch

    from spa_lite.utils.env import environment_info, package_versions
    from spa_lite.utils.io import atomic_torch_save, atomic_write_json, read_json

    t = _resolve(suite, task)
    check_range("episodes", episodes, MIN_SHIP_EPISODES, integer=True)
    wd, od = work_dir(suite, t.name, work), expert_dir(suite, t.name, out)
    if not (wd / "model.zip").exists():
        raise FileNotFoundError(f"no checkpoint for task={t.name!r} in {wd} (train it first)")
    torch.set_num_threads(1)
    meta = read_json(wd / "meta.json")
    spec = expert_suite(suite)
    env = spec.make_gym_env(t.name, seed=TRAIN_SEED_BASE + 10_000 * meta["seed"])
    model = _load_sac(wd / "model.zip", env, meta["seed"], meta["steps"])  # the last checkpoint, as meta.json counts
    env.close()
    state, ameta = _sb3_actor(model, suite, t, meta["steps"])
    od.mkdir(parents=True, exist_ok=True)
    atomic_torch_save({"state_dict": state, "meta": ameta}, od / "actor.pt")
    actor = load_expert(suite, t.name, out)
    t0 = time.process_time()
    ev = evaluate_episodes(actor, t.name, episodes, EVAL_SEED_BASE, progress=progress)
    rets = ev["returns"]
    env = environment_info()
    versions = package_versions(("dm-control", "mujoco", "stable-baselines3", "torch", "numpy", "gymnasium",
                                 "gymnasium-robotics"))
    env_fields = spec.env_fields(t, ameta, meta)
    evaluation = {"episodes": episodes, "seeds": f"{EVAL_SEED_BASE} + k", "deterministic": True,
                  "return_mean": round(float(rets.mean()), 2), "return_std": round(float(rets.std()), 2),
                  "return_min": round(float(rets.min()), 2), "return_max": round(float(rets.max()), 2),
                  "returns": [round(float(r), 2) for r in rets], "cpu_s": None}
    if "success" in ev:
        evaluation.update(success_rate=round(float(ev["success"].mean()), 4), successes=int(ev["success"].sum()),
                          drop_rate=round(float(ev["dropped"].mean()), 4))
    card = {
        "suite": suite, "task": t.name, "cortexbench_env": t.cortexbench, "algorithm": "SAC (stable-baselines3)",
        **env_fields, "steps": int(meta["steps"]),
        "seed": meta["seed"], "sac": meta["sac"], **({"sac_segments": meta["segments"]} if meta.get("segments") else {}),
        "net_arch": meta["net_arch"], "resumes": meta["resumes"],
        "cpu_s": round(float(meta["cpu_s"]), 1), "wall_s": round(float(meta["wall_s"]), 1),
        "evaluation": dict(evaluation, cpu_s=round(time.process_time() - t0, 1)),
        "versions": versions, "python": env.get("python"), "platform": env.get("platform"),
        "time_utc": env.get("time_utc"), "git_commit": env.get("git_commit"),
    }
    atomic_write_json(od / "card.json", card)
    if (wd / "curve.csv").exists():
        curve = pd.read_csv(wd / "curve.csv")
        curve = curve[curve["step"] <= meta["steps"]]
        from spa_lite.utils.io import atomic_write_csv

        atomic_write_csv(od / "curve.csv", curve)
        sr = f", success {evaluation['success_rate']:.0%}" if "success_rate" in evaluation else ""
        _curve_figure(curve, od / "curve.png", f"SAC expert, {suite} {t.name}: {meta['steps']} steps\n"
                                               f"shipped: {rets.mean():.0f} ± {rets.std():.0f}{sr} over {episodes} "
                                               f"episodes", suite, meta.get("segments"))
    print(f"[experts] shipped {t.name} at step {meta['steps']}: return {rets.mean():.1f} ± {rets.std():.1f} "
          f"{evaluation.get('success_rate', '')} over {episodes} episodes → {od}", flush=True)
    return card


def paired_outcomes(a: dict, b: dict) -> dict:
    """Two experts' outcomes on the same starts (:func:`evaluate_episodes` of each): the mean return difference
    b − a with the Wilcoxon signed-rank p, and where the suite scores success the discordant starts (b only, a
    only) with the exact McNemar p (a binomial test on the discordant starts)."""
    from scipy.stats import binomtest, wilcoxon

    ra, rb = np.asarray(a["returns"], float), np.asarray(b["returns"], float)
    if ra.shape != rb.shape or ra.size == 0:
        raise ValueError(f"a has {ra.size} episodes and b {rb.size}; allowed: the same non-zero number (the same starts)")
    for k in ("success", "dropped"):
        for name, ev in (("a", a), ("b", b)):
            if k in ev and np.shape(ev[k]) != ra.shape:
                raise ValueError(f"{name}[{k!r}] has shape {np.shape(ev[k])}; allowed: one value per episode "
                                 f"({ra.size}), as its returns")
    d = rb - ra
    out = {"episodes": int(ra.size), "return_mean_a": float(ra.mean()), "return_mean_b": float(rb.mean()),
           "return_difference": float(d.mean()),
           "return_wilcoxon_p": float(wilcoxon(d).pvalue) if np.any(d != 0) else 1.0}
    if "success" in a and "success" in b:
        sa, sb = np.asarray(a["success"], bool), np.asarray(b["success"], bool)
        won, lost = int((sb & ~sa).sum()), int((sa & ~sb).sum())
        out.update(successes_a=int(sa.sum()), successes_b=int(sb.sum()), both=int((sa & sb).sum()), b_only=won,
                   a_only=lost, mcnemar_exact_p=float(binomtest(won, won + lost, 0.5).pvalue) if won + lost else 1.0)
        if "dropped" in a and "dropped" in b:
            out.update(drops_a=int(np.sum(a["dropped"])), drops_b=int(np.sum(b["dropped"])))
    return out


def compare_experts(suite: str, task: str, a_out, b_out, episodes: int = 50, progress: bool = True) -> dict:
    """The shipped expert of ``task`` under ``a_out`` against the one under ``b_out``, on the card's evaluation
    starts (``EVAL_SEED_BASE + k``), episode by episode (:func:`paired_outcomes`)."""
    t = _resolve(suite, task)
    a, b = load_actor(suite, t.name, a_out), load_actor(suite, t.name, b_out)
    ev = [evaluate_episodes(x, t.name, episodes, EVAL_SEED_BASE, progress=progress) for x in (a, b)]
    return {"suite": suite, "task": t.name, "a": str(a_out), "b": str(b_out), "starts": f"{EVAL_SEED_BASE} + k, k < {episodes}",
            **paired_outcomes(*ev)}


def demo_lookahead(suite: str, task: str) -> Lookahead | None:
    """The search a task's demo expert runs around its shipped actor (None: the actor alone): the suite's
    ``expert_lookahead`` (:data:`spa_lite.embodied.dmc.LOOKAHEAD`, Adroit pen's
    :class:`~spa_lite.embodied.adroit.PenSettings`)."""
    spec = expert_suite(suite)
    return spec.lookahead(spec.resolve(task).name)


def lookahead_card(suite: str, task: str, settings: Lookahead = Lookahead(), out=DEFAULT_OUT, episodes: int = 50,
                   progress: bool = True, write: bool = True) -> dict:
    """The shipped actor of ``task`` plus the simulator search of ``settings`` (:mod:`spa_lite.embodied.lookahead`)
    on the card's evaluation starts, against the actor alone on the same starts (:func:`paired_outcomes`, a = the
    actor, b = the lookahead); with ``write``, stored as the card's ``lookahead`` entry (atomic)."""
    t = _resolve(suite, task)
    check_range("episodes", episodes, 1, integer=True)
    demo = demo_lookahead(suite, t.name)
    if write and settings != demo:
        raise ValueError(f"lookahead={settings}: the card records the search its demos run, {demo}; allowed: "
                         f"those settings, or other ones with --dry-run (write=False)")
    card = read_card(suite, t.name, out)
    actor = load_expert(suite, t.name, out)
    seeds = range(EVAL_SEED_BASE, EVAL_SEED_BASE + episodes)
    with expert_suite(suite).make_env(t.name, None) as env:
        alone = run_policy(env, actor, seeds, progress, f"actor {t.name}")
        t0 = time.process_time()
        plan = LookaheadExpert(env, actor, settings)
        ev = run_policy(env, plan.act, seeds, progress, f"lookahead {t.name}", reset=plan.reset,
                        extra=lambda: {"overrides": plan.overrides, "steps": plan.steps})
        cpu = time.process_time() - t0
    rets = ev["returns"]
    evaluation = {"episodes": episodes, "seeds": f"{EVAL_SEED_BASE} + k", "return_mean": round(float(rets.mean()), 2),
                  "return_std": round(float(rets.std()), 2), "returns": [round(float(r), 2) for r in rets],
                  "override_fraction": round(float(ev["overrides"].sum() / ev["steps"].sum()), 4),
                  "cpu_s": round(cpu, 1), "cpu_s_per_episode": round(cpu / episodes, 2)}
    if "success" in ev:
        evaluation.update(success_rate=round(float(ev["success"].mean()), 4), successes=int(ev["success"].sum()),
                          drop_rate=round(float(ev["dropped"].mean()), 4))
    entry = {"settings": asdict(settings), "evaluation": evaluation,
             "paired_vs_actor": paired_outcomes(alone, ev), "time_utc": environment_info().get("time_utc")}
    if write:
        atomic_write_json(expert_dir(suite, t.name, out) / "card.json", dict(card, lookahead=entry))
    return entry


# ----------------------------------------------------------------------------- CLI

@dataclass
class _ExpertArgs:
    suite: str = "dmc"
    """dmc | adroit"""
    task: str = ""
    """a task of the suite (e.g. walker-walk)"""
    out: str = str(DEFAULT_OUT)
    """where shipped experts live"""
    no_progress: bool = False
    """no progress bars"""
    episodes: int = MIN_SHIP_EPISODES
    """evaluation episodes (at least MIN_SHIP_EPISODES = 20 for a card)"""


@dataclass
class TrainCmd(_ExpertArgs):
    """train (or resume) a SAC expert, then evaluate and ship it"""

    work: str = str(DEFAULT_WORK)
    """checkpoints and replay buffers"""
    steps: int | None = None
    """policy steps in all (default per task: DEFAULT_STEPS)"""
    seed: int = 0
    """SAC seed"""
    eval_every: int = 10_000
    """policy steps between the learning curve's evaluations"""
    gradient_steps: int | None = None
    """SAC gradient steps per train_freq env steps from here on (unset: the run's own); recorded in the card"""


@dataclass
class ShipCmd(_ExpertArgs):
    """evaluate a trained expert and write its card and actor"""

    work: str = str(DEFAULT_WORK)
    """checkpoints and replay buffers"""


@dataclass
class EvaluateCmd(_ExpertArgs):
    """evaluate a shipped expert"""


@dataclass
class DistillCmd(_ExpertArgs):
    """distil relocate's scripted expert into a learnable MLP of the state (DAgger), then evaluate and ship it"""

    suite: str = "adroit"
    """adroit"""
    task: str = "relocate"
    """relocate"""
    work: str = str(DEFAULT_WORK)
    """per-round checkpoints (labelled states, students)"""
    episodes: int = 50
    """evaluation starts of the card"""
    dagger: DaggerSettings = DaggerSettings()
    """the distillation (spa_lite.embodied.distill)"""


@dataclass
class CompareCmd(_ExpertArgs):
    """two shipped experts of a task on the same evaluation starts, episode by episode (paired tests)"""

    against: str = ""
    """the other experts folder (its expert is b, --out's is a)"""
    episodes: int = 50
    """evaluation starts, EVAL_SEED_BASE + k (a card's: 50)"""
    save: str | None = None
    """also write the comparison to this JSON file"""


@dataclass
class LookaheadCmd(_ExpertArgs):
    """the shipped actor plus a search in the simulator (spa_lite.embodied.lookahead) on the card's starts,
    against the actor alone on the same starts; written into the card as its 'lookahead' entry"""

    episodes: int = 50
    """evaluation starts, EVAL_SEED_BASE + k (a card's: 50)"""
    candidates: int | None = None
    """first actions tried at each step (unset: the task's demo setting, demo_lookahead)"""
    horizon: int | None = None
    """steps each candidate is rolled out (unset: the task's demo setting)"""
    sigma: float | None = None
    """Gaussian σ around the actor's normalised action (unset: the task's demo setting)"""
    dry_run: bool = False
    """print the evaluation, leave the card as it is"""


@dataclass
class ListCmd:
    """the shipped experts with their returns"""


ExpertCommand = Union[Annotated[TrainCmd, tyro.conf.subcommand("train")], Annotated[ShipCmd, tyro.conf.subcommand("ship")],
                      Annotated[EvaluateCmd, tyro.conf.subcommand("evaluate")],
                      Annotated[DistillCmd, tyro.conf.subcommand("distill")],
                      Annotated[CompareCmd, tyro.conf.subcommand("compare")],
                      Annotated[LookaheadCmd, tyro.conf.subcommand("lookahead")],
                      Annotated[ListCmd, tyro.conf.subcommand("list")]]


def main(argv: list[str] | None = None) -> int:
    from spa_lite.utils.tyro_cli import parse_cli

    args, code = parse_cli(ExpertCommand, argv, prog="python -m spa_lite.embodied.experts",
                           description=__doc__.split("\n\n")[0])
    if args is None:
        return code
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        if isinstance(args, ListCmd):
            for suite in SUITES:
                for t in _tasks(suite):
                    d = expert_dir(suite, t)
                    if (d / "card.json").exists():
                        c = read_card(suite, t)
                        e = c["evaluation"]
                        sr = f"  success {e['success_rate']:.0%}" if "success_rate" in e else ""
                        print(f"{suite} {t:<13} steps {c['steps']:>7}  return {e['return_mean']:7.1f} ± "
                              f"{e['return_std']:5.1f}{sr} ({e['episodes']} ep.)  cpu {c['cpu_s'] / 3600:.2f} h")
                    else:
                        print(f"{suite} {t:<13} (no SAC expert shipped)")
            return 0
        check_choice("suite", args.suite, SUITES)
        if not args.task:
            raise ValueError(f"task={args.task!r}: --task is required (a task of suite {args.suite!r})")
        _resolve(args.suite, args.task)
        check_range("episodes", args.episodes,
                    1 if isinstance(args, (EvaluateCmd, CompareCmd, LookaheadCmd)) else MIN_SHIP_EPISODES, integer=True)
        if isinstance(args, DistillCmd):
            if args.suite != "adroit":
                raise ValueError(f"suite={args.suite!r}: distill serves Adroit relocate's script; allowed: 'adroit'")
            result = distill(args.task, args.dagger, args.work, progress=not args.no_progress)
            card = ship_distilled(args.task, result, args.out, args.episodes)
        elif isinstance(args, TrainCmd):
            if args.steps is not None:
                check_range("steps", args.steps, 1, integer=True)
            check_range("eval_every", args.eval_every, 1, integer=True)
            card = train(args.suite, args.task, args.steps, args.seed, args.eval_every, args.work, args.out,
                         args.episodes, progress=not args.no_progress, gradient_steps=args.gradient_steps)
        elif isinstance(args, CompareCmd):
            if not args.against:
                raise ValueError("against='': --against is required (the other experts folder)")
            card = compare_experts(args.suite, args.task, args.out, args.against, args.episodes,
                                   progress=not args.no_progress)
            if args.save:
                atomic_write_json(Path(args.save), card)
        elif isinstance(args, LookaheadCmd):
            base = demo_lookahead(args.suite, args.task) or Lookahead()
            given = {k: getattr(args, k) for k in ("candidates", "horizon", "sigma") if getattr(args, k) is not None}
            card = lookahead_card(args.suite, args.task, replace(base, **given), args.out, args.episodes,
                                  progress=not args.no_progress, write=not args.dry_run)
        elif isinstance(args, ShipCmd):
            card = ship(args.suite, args.task, args.work, args.out, args.episodes, progress=not args.no_progress)
        else:
            actor = load_expert(args.suite, args.task, args.out)
            ev = evaluate_episodes(actor, args.task, args.episodes, EVAL_SEED_BASE, progress=not args.no_progress)
            rets = ev["returns"]
            card = {"task": args.task, "episodes": args.episodes, "return_mean": float(rets.mean()),
                    "return_std": float(rets.std())}
            if "success" in ev:
                card["success_rate"] = float(ev["success"].mean())
        print(json.dumps(card.get("evaluation", card), indent=1, default=str))
    except (ValueError, FileNotFoundError) as e:
        print(f"experts: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
