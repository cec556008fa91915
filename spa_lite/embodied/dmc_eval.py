"""DMControl with a frozen encoder: CortexBench's behaviour cloning, per (task, seed), and the state ceiling.

    python -m spa_lite.embodied.dmc_eval --encoders random:tiny zoo:mae-tiny-2k --budget default
    spa-lite dmc --encoders random:tiny --budget smoke

The protocol (VC-1's CortexBench ``mujoco_vc/visual_imitation``, ``DMC_BC_config.yaml``; sources in
``docs/notes/cortexbench_issue14.md``): camera 0 frames → the frozen encoder's [CLS] → frame history 3
fused as for Meta-World (:func:`spa_lite.embodied.policy.fuse_history`), **no proprioception**; the VC-1
BatchNorm MLP (256, 256, 256) ReLU, MSE, Adam 1e-3, batch 256, 100 epochs, embeddings precomputed once
(:mod:`spa_lite.embodied.bc`); 100 demonstrations; 10 evaluation episodes per training seed (100, 200,
300), episode ``e`` of seed ``s`` seeded ``s + e``; the score is the mean episode return ÷ 10 (0–100) —
the return on dm_control's 0–1000 scale over 500 policy steps with action repeat 2
(:mod:`spa_lite.embodied.dmc`). VC-1 evaluates every 5 epochs and logs the running maximum
(``eval_every=5, score="max"``: the ``paper`` budget); the default scores the last epoch only.

Demonstrations: our SAC experts' (``data/experts/dmc``, :mod:`spa_lite.embodied.experts`), all kept by
default (no return filter, as CortexBench keeps all; ``demo_min_return`` keeps only episodes at or above a
return — our reacher-easy expert scores ~0 on about a quarter of its starts), cached under the demo root
(``data/demos``). The **state
ceiling** (``obs_mode="state"``, method ``state-oracle``): the same policy and training on the flat
dm_control state (no history: it holds velocities), the same demos and episodes.

Output of :func:`run_dmc` (one method; resumable as :func:`spa_lite.embodied.runner.run_embodied`):
``pairs/<task>__seed<seed>.json`` per finished (task, seed) (atomic; a rerun skips them; other parameters
raise), ``results.csv`` (long format: benchmark ``dmc``, suite ``dmc-lite``, ``value`` = return ÷ 10,
``value_raw`` = the mean return, scale ``0-100``; :mod:`spa_lite.paper.metrics` reads it as the paper's
``appx_vc1.csv``, whose DMC task names are :data:`spa_lite.embodied.dmc.PAPER_TASK_NAMES`),
``episodes.csv`` (task, method, seed, episode, episode_seed, return, score) and ``result.json``.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
import torch

from spa_lite.embodied.bc import BCConfig, demo_embeddings, encoder_fingerprint, train_policies
from spa_lite.embodied.budgets import check_seed_spacing
from spa_lite.embodied.demos import DEMO_ROOT
from spa_lite.embodied.dmc import (DMC_TASKS, HORIZON, DMCEnv, collect_demos, demo_cache_path, demo_returns,
                                   expert_id, resolve_dmc_task)
from spa_lite.embodied.envs import frames_to_tensor
from spa_lite.embodied.policy import BCPolicy, HistoryBuffer, PolicyConfig, fuse_history
from spa_lite.embodied.results import COLUMNS
from spa_lite.embodied.rollout import cached_encoder, make_pool, map_episodes
from spa_lite.embodied.runner import PAPER_SEEDS, episode_seeds, frozen_encoder, method_name, params_hash, parse_seeds
from spa_lite.utils.device import module_device, resolve_device
from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_csv, atomic_write_json, read_json
from spa_lite.utils.progress import progress as tqdm
from spa_lite.utils.validate import check_choice, check_range

BENCHMARK = "dmc"
SUITE = "dmc-lite"
CEILING = "state-oracle"
OBS_MODES = ("pixels", "state")
EPISODE_COLUMNS = ["task", "method", "seed", "episode", "episode_seed", "return", "score"]


def parse_dmc_tasks(tasks) -> list[str]:
    """``"all"`` / ``"dmc"`` → the five; else each name (short or CortexBench id) → its short name."""
    if tasks is None or tasks in ("all", "dmc") or tasks in (["all"], ["dmc"]):
        return list(DMC_TASKS)
    items = [t.strip() for t in tasks.split(",") if t.strip()] if isinstance(tasks, str) else list(tasks)
    if not items:
        raise ValueError(f"tasks={tasks!r} must name at least one DMControl task; allowed: {list(DMC_TASKS)} or 'all'")
    out = [resolve_dmc_task(t).name for t in items]
    if len(set(out)) != len(out):
        raise ValueError(f"tasks={tasks!r} names a task twice")
    return out


@dataclass(frozen=True)
class DMCBudget:
    name: str
    tasks: tuple[str, ...]
    demos: int
    episodes: int
    seeds: tuple[int, ...]
    epochs: int
    eval_every: int
    score: str
    description: str

    def config(self) -> dict:
        return dict(tasks=list(self.tasks), demos=self.demos, episodes=self.episodes, seeds=list(self.seeds),
                    epochs=self.epochs, eval_every=self.eval_every, score=self.score)


DMC_BUDGETS: dict[str, DMCBudget] = {b.name: b for b in (
    DMCBudget("smoke", ("reacher-easy",), 2, 1, (100,), 2, 0, "last",
              "one task, 2 demos, 1 episode, 2 epochs: seconds; resolves nothing"),
    DMCBudget("default", tuple(DMC_TASKS), 25, 10, PAPER_SEEDS, 100, 0, "last",
              "the 5 tasks x 3 seeds x 10 episodes of CortexBench, 25 demos (not 100) and the last epoch scored "
              "(CPU-sized)"),
    DMCBudget("paper", tuple(DMC_TASKS), 100, 10, PAPER_SEEDS, 100, 5, "max",
              "CortexBench's: 100 demos, 10 episodes every 5 epochs, the running maximum reported"),
)}


def get_dmc_budget(name: str) -> DMCBudget:
    check_choice("budget", name, tuple(DMC_BUDGETS))
    return DMC_BUDGETS[name]


@dataclass
class DMCEvalConfig:
    """A DMControl evaluation of one encoder (CortexBench's protocol)."""

    encoder: str = "random:tiny"  # run folder, checkpoint, "random:<preset>[:<seed>]", "zoo:<release>", "control:pixels8"
    method: str | None = None  # name in the results (default: from the encoder; "state-oracle" in state mode)
    tasks: list[str] = field(default_factory=lambda: list(DMC_TASKS))
    demos: int = 100  # expert demonstrations per task (CortexBench: 100)
    episodes: int = 10  # evaluation episodes per (task, seed) (CortexBench: 10)
    seeds: list[int] = field(default_factory=lambda: list(PAPER_SEEDS))
    epochs: int = 100  # BC epochs (VC-1: 100)
    batch_size: int = 256
    lr: float = 1e-3
    history: int = 3  # frames fused flare-style (VC-1: 3); the state ceiling uses 1
    eval_every: int = 0  # also evaluate every N epochs (VC-1: 5); 0 = after the last epoch only
    score: Literal["last", "max"] = "last"
    horizon: int = HORIZON  # policy steps per evaluation episode (500; shorter only for quick checks)
    size: int | None = None  # rendered side in px (None: the encoder's img_size)
    obs_mode: Literal["pixels", "state"] = "pixels"
    demo_seed: int = 0
    demo_min_return: float | None = None  # keep only demos with at least this return (None: all, as CortexBench)
    workers: int = 2
    budget: str = "custom"
    device: str = "cpu"

    @classmethod
    def from_budget(cls, budget: str, **overrides) -> "DMCEvalConfig":
        b = get_dmc_budget(budget)
        sized = sorted(k for k in b.config() if k in overrides)
        label = b.name if not sized else f"{b.name}+" + ",".join(sized)
        return cls(**{**b.config(), **overrides, "budget": label})

    def __post_init__(self) -> None:
        self.tasks = parse_dmc_tasks(self.tasks)
        self.seeds = parse_seeds(self.seeds)
        check_range("demos", self.demos, 1, integer=True)
        check_range("episodes", self.episodes, 1, integer=True)
        check_range("epochs", self.epochs, 1, integer=True)
        check_range("batch_size", self.batch_size, 2, integer=True)
        check_range("lr", self.lr, 0, lo_inclusive=False)
        check_range("history", self.history, 1, integer=True)
        check_range("eval_every", self.eval_every, 0, integer=True)
        check_choice("score", self.score, ("last", "max"))
        if self.score == "max" and self.eval_every == 0:
            raise ValueError("score='max' needs eval_every > 0 (a running max over periodic evaluations)")
        check_range("horizon", self.horizon, 1, HORIZON, integer=True)
        if self.size is not None:
            check_range("size", self.size, 8, 1024, integer=True)
        check_choice("obs_mode", self.obs_mode, OBS_MODES)
        check_range("demo_seed", self.demo_seed, 0, integer=True)
        if self.demo_min_return is not None:
            check_range("demo_min_return", self.demo_min_return, 0, 1000)
        check_range("workers", self.workers, 1, 64, integer=True)
        self.device = str(resolve_device(self.device))
        if self.method is None:
            self.method = CEILING if self.obs_mode == "state" else method_name(self.encoder)
        check_seed_spacing(self.seeds, self.episodes)
        if max(self.seeds) + self.episodes > 1_000_000:
            raise ValueError(f"seeds + episodes must stay below the demo seeds (1e6); got seeds={self.seeds}")

    @property
    def history_used(self) -> int:
        return 1 if self.obs_mode == "state" else self.history

    def pair_params(self) -> dict:
        d = dataclasses.asdict(self)
        for k in ("tasks", "seeds", "workers", "budget", "device"):
            d.pop(k)
        return d

    def score_rule(self) -> str:
        return "last epoch" if self.score == "last" else f"max over evals every {self.eval_every} epochs (VC-1)"

    def note(self) -> str:
        return f"return / 10; {self.score_rule()}; {self.episodes} episodes; {self.demos} demos"


# ----------------------------------------------------------------------------- demos → policy inputs

def dmc_dataset(demos: list[dict], embs: list[torch.Tensor] | None, history: int, obs_mode: str = "pixels"
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """All demonstration steps: inputs X [N, F] (fused features, or the state) and actions Y [N, A]."""
    if not demos:
        raise ValueError("demos is empty: behaviour cloning needs at least one demonstration")
    if obs_mode == "pixels" and embs is None:
        raise ValueError("obs_mode='pixels' needs the demos' embeddings")
    xs = [torch.as_tensor(d["state"], dtype=torch.float32) if obs_mode == "state" else fuse_history(embs[i], history)
          for i, d in enumerate(demos)]
    ys = [torch.as_tensor(d["actions"], dtype=torch.float32) for d in demos]
    return torch.cat(xs), torch.cat(ys)


# ----------------------------------------------------------------------------- rollouts

@dataclass
class DMCRolloutSpec:
    """Everything a worker needs to roll out one DMC policy (picklable)."""

    task: str
    size: int
    horizon: int
    policy_config: dict
    policy_state: dict
    encoder: str | None = None  # None: state mode
    history: int = 3
    device: str = "cpu"


_DENVS: dict[str, DMCEnv] = {}


def _dmc_env(task: str, horizon: int) -> DMCEnv:
    key = f"{task}/{horizon}"
    if key not in _DENVS:
        _DENVS[key] = DMCEnv(task, horizon=horizon)
    return _DENVS[key]


def close_dmc_cached() -> None:
    for env in _DENVS.values():
        env.close()
    _DENVS.clear()


@torch.no_grad()
def run_dmc_one(spec: DMCRolloutSpec, episode_seed: int) -> dict[str, Any]:
    """One evaluation episode: its ``return`` (0–1000 over the full horizon)."""
    env = _dmc_env(spec.task, spec.horizon)
    enc = cached_encoder(spec.encoder, spec.device, spec.size) if spec.encoder is not None else None
    policy = BCPolicy(PolicyConfig(**spec.policy_config))
    policy.load_state_dict(spec.policy_state)
    policy.eval()
    buf = HistoryBuffer(spec.history)
    s, done, ret = env.reset(int(episode_seed)), False, 0.0
    while not done:
        if enc is None:
            x = torch.as_tensor(s)[None]
        else:
            img = frames_to_tensor(env.render(spec.size)[None]).to(module_device(enc))
            x = buf.push(enc.forward_features(img)["cls"][0].cpu())[None]
        a = np.clip(policy(x)[0].numpy(), -1.0, 1.0)
        s, r, done, _ = env.step(a)
        ret += r
    return {"episode_seed": int(episode_seed), "return": float(ret)}


def _dmc_job(job: tuple[DMCRolloutSpec, int]) -> dict[str, Any]:
    return run_dmc_one(*job)


# ----------------------------------------------------------------------------- one method

def _pair_path(out: Path, task: str, seed: int) -> Path:
    return out / "pairs" / f"{task}__seed{seed}.json"


def _row(cfg: DMCEvalConfig, task: str, seed: int, mean_return: float) -> dict:
    return {"benchmark": BENCHMARK, "suite": SUITE, "task": task, "method": cfg.method, "seed": int(seed),
            "value": mean_return / 10.0, "value_raw": f"{mean_return:.2f}", "scale": "0-100", "note": cfg.note()}


def dmc_demos(cfg: DMCEvalConfig, task: str, size: int | None, demo_root, progress: bool, experts=None) -> list[dict]:
    try:
        return collect_demos(task, n=cfg.demos, size=size, seed=cfg.demo_seed, root=demo_root, experts=experts,
                             min_return=cfg.demo_min_return, progress=progress)
    except RuntimeError as e:
        raise ValueError(f"demo_min_return={cfg.demo_min_return}: {e}; allowed: a lower threshold, fewer demos "
                         f"or None (keep all)") from None


def run_dmc(cfg: DMCEvalConfig, out_dir: str | Path, demo_root: str | Path = DEMO_ROOT, progress: bool = True,
            experts=None) -> pd.DataFrame:
    """Evaluate ``cfg`` into ``out_dir`` (resumable); returns the long-format results (one row per task, seed)."""
    out = Path(out_dir)
    encoder, size, fp = frozen_encoder(cfg.encoder if cfg.obs_mode == "pixels" else None, cfg.device, cfg.size)
    for t in cfg.tasks:  # every expert must be shipped before anything is rendered
        expert_id(t, experts)
    params = {**cfg.pair_params(), "size": size}
    # a (task, seed) record depends on its own task's expert only, so adding a task to a finished run resumes it
    task_params = {t: {**params, "expert": expert_id(t, experts)} for t in cfg.tasks}
    pairs: dict[tuple[str, int], dict] = {}
    timings: dict[str, float] = {}
    pool = None
    out.mkdir(parents=True, exist_ok=True)
    try:
        for task in tqdm(cfg.tasks, desc=f"dmc [{cfg.method}]", disable=not progress):
            todo = []
            for seed in cfg.seeds:
                p = _pair_path(out, task, seed)
                if p.exists():
                    done = read_json(p)
                    if done["params_hash"] != params_hash(task_params[task]):
                        raise ValueError(f"out_dir={str(out)!r} holds {p.name} from different parameters "
                                         f"({done['params']}); use a new out_dir")
                    pairs[(task, seed)] = done
                else:
                    todo.append(seed)
            if not todo:
                continue
            t0 = time.time()
            demos = dmc_demos(cfg, task, size if encoder is not None else None, demo_root, progress, experts)
            embs = None
            if encoder is not None:
                cache = demo_cache_path(demo_root, task, size, cfg.demos, cfg.demo_seed, expert_id(task, experts),
                                        cfg.demo_min_return)
                embs = demo_embeddings(encoder, demos, cache=cache.with_name(cache.stem + f"__features_{fp}.pt"),
                                       progress=progress)
            x, y = dmc_dataset(demos, embs, cfg.history_used, cfg.obs_mode)
            bcc = BCConfig(epochs=cfg.epochs, batch_size=cfg.batch_size, lr=cfg.lr)
            keep = list(range(cfg.eval_every, cfg.epochs, cfg.eval_every)) if cfg.eval_every else []
            if pool is None and cfg.workers > 1:
                pool = make_pool(cfg.workers)
            trained = train_policies(x, y, bcc, todo, keep_epochs=keep, pool=pool, progress=progress,
                                     desc=f"bc {task} {cfg.obs_mode}", device=cfg.device)
            timings[f"{task}/demos_bc_s"] = round(time.time() - t0, 2)
            for seed, tr in zip(todo, trained):
                t1 = time.time()
                eps = episode_seeds(seed, cfg.episodes)
                curve = []
                for epoch in sorted(tr["states"]):
                    spec = DMCRolloutSpec(task=task, size=size, horizon=cfg.horizon,
                                          policy_config=dataclasses.asdict(tr["policy_config"]),
                                          policy_state=tr["states"][epoch], encoder=cfg.encoder if encoder else None,
                                          history=cfg.history_used, device=cfg.device)
                    res = map_episodes(_dmc_job, spec, eps, pool=pool, progress=progress,
                                       desc=f"{task} s{seed} ep{epoch}")
                    curve.append({"epoch": epoch, "mean_return": float(np.mean([r["return"] for r in res])),
                                  "episodes": res})
                best = max(curve, key=lambda c: c["mean_return"]) if cfg.score == "max" else curve[-1]
                record = {"row": _row(cfg, task, seed, best["mean_return"]), "params": task_params[task],
                          "params_hash": params_hash(task_params[task]),
                          "bc": {"epochs": bcc.epochs, "samples": int(len(x)), "in_dim": int(x.shape[1]),
                                 "loss": tr["losses"]},
                          "curve": [{"epoch": c["epoch"], "mean_return": c["mean_return"]} for c in curve],
                          "scored_epoch": best["epoch"], "episodes": best["episodes"],
                          "wall_s": round(time.time() - t1, 2),
                          "demo_seeds": [int(d["episode_seed"]) for d in demos], "demo_returns": demo_returns(demos),
                          "environment": environment_info()}
                atomic_write_json(_pair_path(out, task, seed), record)
                pairs[(task, seed)] = record
    finally:
        if pool is not None:
            pool.close()
            pool.join()
        close_dmc_cached()
    if encoder is not None and encoder_fingerprint(encoder) != fp:
        raise RuntimeError("the encoder's weights changed during the DMC evaluation (it must stay frozen)")
    order = [(t, s) for t in cfg.tasks for s in cfg.seeds]
    df = pd.DataFrame([pairs[k]["row"] for k in order], columns=COLUMNS)
    eps = dmc_episode_frame(cfg.method, {k: pairs[k]["episodes"] for k in order})
    atomic_write_csv(out / "results.csv", df)
    atomic_write_csv(out / "episodes.csv", eps)
    atomic_write_json(out / "result.json", {
        "method": cfg.method, "obs_mode": cfg.obs_mode, "budget": cfg.budget, "score_rule": cfg.score_rule(),
        "score": "mean episode return / 10 (0-100)",
        "params": {**params, "experts": {t: task_params[t]["expert"] for t in cfg.tasks}, "tasks": cfg.tasks,
                   "seeds": cfg.seeds},
        "per_task_mean": {t: {"mean": float(df[df.task == t].value.mean()), "std": float(df[df.task == t].value.std(ddof=1))
                              if len(cfg.seeds) > 1 else 0.0, "seeds": len(cfg.seeds)} for t in cfg.tasks},
        "mean": float(df["value"].mean()),
        "demo_seeds": {t: pairs[(t, cfg.seeds[0])]["demo_seeds"] for t in cfg.tasks},
        "demo_returns": {t: pairs[(t, cfg.seeds[0])]["demo_returns"] for t in cfg.tasks},
        "episode_seeds": {str(s): episode_seeds(s, cfg.episodes) for s in cfg.seeds},
        "encoder_fingerprint": fp, "timings": timings, "environment": environment_info()})
    return df


def dmc_episode_frame(method: str, episodes: dict[tuple[str, int], list[dict]]) -> pd.DataFrame:
    rows = [{"task": task, "method": method, "seed": int(seed), "episode": int(r["episode_seed"]) - int(seed),
             "episode_seed": int(r["episode_seed"]), "return": float(r["return"]), "score": float(r["return"]) / 10.0}
            for (task, seed), eps in episodes.items() for r in eps]
    return pd.DataFrame(rows, columns=EPISODE_COLUMNS)


# ----------------------------------------------------------------------------- several methods

def dmc_configs(encoders, budget: str = "default", ceiling: bool = True, **overrides) -> list[DMCEvalConfig]:
    from spa_lite.embodied.compare import check_encoders

    encoders = [encoders] if isinstance(encoders, str) else list(encoders)
    for k in ("obs_mode", "encoder", "method"):
        if k in overrides:
            raise ValueError(f"{k}= is set per method by the comparison; remove it from the options")
    cfgs = [DMCEvalConfig.from_budget(budget, encoder=e, **overrides) for e in encoders]
    names = [c.method for c in cfgs]
    if len(set(names)) != len(names):
        raise ValueError(f"encoders={encoders!r} give duplicate method names {names}")
    if encoders:
        check_encoders(encoders, [overrides["size"]] if overrides.get("size") else ())
    if ceiling:
        cfgs.append(DMCEvalConfig.from_budget(budget, obs_mode="state", **overrides))
    if not cfgs:
        raise ValueError("encoders=[] with ceiling=False: nothing to evaluate")
    return cfgs


def score_intervals(episodes: pd.DataFrame, n_boot: int = 2000, level: float = 0.95, seed: int = 0) -> dict:
    """Per method: the mean score over tasks with a two-level bootstrap interval (training seeds, then episodes
    within a seed; :func:`spa_lite.embodied.stats.hierarchical_bootstrap`); per pair of methods: the **paired**
    difference (same task, training seed and episode seed — the design pairs them) with its interval and verdict.
    Scores are returns ÷ 10, so the bootstrap is that of a mean of continuous values."""
    from spa_lite.embodied.stats import hierarchical_bootstrap
    from spa_lite.stats import verdict

    units = ["task", "seed", "episode_seed"]
    wide = episodes.pivot_table(index=units, columns="method", values="score", sort=False)
    methods = list(dict.fromkeys(episodes["method"]))
    strata, clusters = (wide.index.get_level_values(k).to_numpy() for k in ("task", "seed"))
    out: dict[str, Any] = {"methods": {}, "differences": []}
    for m in methods:
        out["methods"][m] = hierarchical_bootstrap(wide[m].to_numpy(), strata, clusters, n_boot, level, seed).as_dict()
    for i, a in enumerate(methods):
        for b in methods[i + 1:]:
            both = wide[[a, b]].dropna()
            if both.empty:
                continue
            d = hierarchical_bootstrap((both[a] - both[b]).to_numpy(), both.index.get_level_values("task").to_numpy(),
                                       both.index.get_level_values("seed").to_numpy(), n_boot, level, seed)
            out["differences"].append({"a": a, "b": b, "difference": d.as_dict(),
                                       "verdict": verdict(d, a, b, lower_is_better=False),
                                       "unit": "points of the mean score (return / 10) over tasks"})
    return out


def run_dmc_comparison(encoders, out_dir: str | Path, budget: str = "default", ceiling: bool = True,
                       demo_root: str | Path = DEMO_ROOT, progress: bool = True, experts=None, **overrides) -> dict:
    """Evaluate ``encoders`` (+ the state ceiling) on a DMC budget into ``out_dir/<method>/`` (resumable);
    ``out_dir`` gets every method's ``results.csv`` / ``episodes.csv`` and a ``result.json`` with the per-task
    mean ± std over seeds (scores, return ÷ 10) and each method's gap to the ceiling."""
    from spa_lite.embodied.compare import run_methods

    cfgs = dmc_configs(encoders, budget, ceiling, **overrides)
    out = Path(out_dir)
    t0 = time.time()
    df, episodes, walls = run_methods([(c.method, lambda d, c=c: run_dmc(c, d, demo_root=demo_root,
                                                                          progress=progress, experts=experts))
                                       for c in cfgs], out)
    tm = df.groupby(["method", "task"], sort=False)["value"].agg(["mean", "std"]).reset_index()
    means = df.groupby("method", sort=False)["value"].mean()
    summary = {"benchmark": BENCHMARK, "suite": SUITE, "score": "mean episode return / 10 (0-100)",
               "budget": cfgs[0].budget, "per_task": {m: {r.task: {"mean": float(r.mean), "std": float(r.std)}
                                                          for r in tm[tm.method == m].itertuples()} for m in means.index},
               "mean": {m: float(v) for m, v in means.items()},
               "gap_to_ceiling": ({m: float(means[CEILING] - v) for m, v in means.items() if m != CEILING}
                                  if ceiling else None),
               "intervals": score_intervals(episodes),
               "interval_method": "two-level bootstrap (training seeds, then episodes), paired for differences",
               "wall_s": {**walls, "total": round(time.time() - t0, 1)}, "environment": environment_info()}
    atomic_write_json(out / "result.json", summary)
    return summary


def main(argv: list[str] | None = None) -> int:
    import argparse
    import os
    import sys

    os.environ.setdefault("MUJOCO_GL", "egl")
    ap = argparse.ArgumentParser(prog="python -m spa_lite.embodied.dmc_eval",
                                 description="DMControl (CortexBench protocol) on frozen encoders + the state ceiling")
    ap.add_argument("--encoders", nargs="*", default=["random:tiny"])
    ap.add_argument("--budget", default="default", help=f"one of {list(DMC_BUDGETS)}")
    ap.add_argument("--out", default="results/dmc/default")
    ap.add_argument("--tasks", help=f"comma-separated, from {list(DMC_TASKS)} (budget's)")
    for k in ("demos", "episodes", "epochs", "eval_every", "horizon", "size"):
        ap.add_argument(f"--{k.replace('_', '-')}", type=int)
    ap.add_argument("--seeds")
    ap.add_argument("--score")
    ap.add_argument("--demo-min-return", type=float, help="keep only demos with at least this return (default: all)")
    ap.add_argument("--no-ceiling", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--demo-root", default=str(DEMO_ROOT))
    ap.add_argument("--experts", default=None, help="shipped experts folder (default data/experts)")
    a = ap.parse_args(argv)
    kw = {k: getattr(a, k) for k in ("tasks", "demos", "episodes", "epochs", "eval_every", "horizon", "size",
                                     "seeds", "score", "demo_min_return") if getattr(a, k) is not None}
    try:
        s = run_dmc_comparison(a.encoders, a.out, a.budget, ceiling=not a.no_ceiling, demo_root=a.demo_root,
                               experts=a.experts, workers=a.workers, device=a.device, **kw)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr, flush=True)
        return 2
    rows = {m: {**{t: f"{v['mean']:.1f}" for t, v in per.items()}, "mean": f"{s['mean'][m]:.1f}"}
            for m, per in s["per_task"].items()}
    print(pd.DataFrame(rows).T.to_string())
    return 0


__all__ = ["BENCHMARK", "SUITE", "CEILING", "DMC_BUDGETS", "DMCBudget", "get_dmc_budget", "DMCEvalConfig",
           "parse_dmc_tasks", "dmc_dataset", "DMCRolloutSpec", "run_dmc_one", "run_dmc", "dmc_episode_frame",
           "dmc_configs", "run_dmc_comparison", "score_intervals", "close_dmc_cached", "main"]

if __name__ == "__main__":
    import sys

    sys.exit(main())
