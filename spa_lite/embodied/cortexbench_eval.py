"""CortexBench's ``mujoco_vc`` behaviour cloning on a frozen encoder, per (task, seed), for DMControl and Adroit.

    python -m spa_lite.embodied.dmc_eval --encoders random:tiny zoo:mae-tiny-2k --budget default
    python -m spa_lite.embodied.adroit_eval --encoders random:tiny --budget default

VC-1's CortexBench runs DMControl and Adroit through the same ``mujoco_vc/visual_imitation`` code
(``DMC_BC_config.yaml``, ``Adroit_BC_config.yaml``; sources in ``docs/notes/cortexbench_issue14.md``): the
camera's frames → the frozen encoder's [CLS] → frame history 3 fused as for Meta-World
(:func:`spa_lite.embodied.policy.fuse_history`), **with** the suite's proprioception appended (Adroit: the
joint angles; DMControl: none); the VC-1 BatchNorm MLP (256, 256, 256) ReLU, MSE, Adam 1e-3, batch 256, 100
epochs, embeddings precomputed once (:mod:`spa_lite.embodied.bc`); 10 (DMC) / 25 (Adroit) evaluation
episodes per training seed (100, 200, 300), episode ``e`` of seed ``s`` seeded ``s + e``. VC-1 evaluates every
5 epochs and logs the running maximum (``eval_every=5, score="max"``: the ``paper`` budgets); the default
scores the last epoch only. The **state ceiling** (``obs_mode="state"``, method ``state-oracle``): the same
policy and training on the suite's full state (no history), the same demos and episodes.

A suite is a :class:`Suite` adapter: its tasks, env, demonstrations (cached, keyed by the expert's id), its
proprioception and its per-episode score on 0-100 (DMC: return ÷ 10; Adroit: 100 × the success rule).

Output of :func:`run_suite` (one method; resumable): ``pairs/<task>__seed<seed>.json`` per finished (task,
seed) (atomic; a rerun skips them; other parameters raise), ``results.csv`` (long format; ``value`` the mean
score 0-100; :mod:`spa_lite.paper.metrics` reads it as the paper's ``appx_vc1.csv``), ``episodes.csv`` (one
row per episode: the unit of every interval) and ``result.json``.
"""
from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Literal

import numpy as np
import pandas as pd
import torch

from spa_lite.embodied.bc import BCConfig, demo_embeddings, encoder_fingerprint
from spa_lite.embodied.budgets import check_seed_spacing, record_params, score_rule_text
from spa_lite.embodied.cli_flags import ReadoutFlags, RunFlags, SizeFlags, given, out_dir, run_cli
from spa_lite.embodied.demos import DEMO_ROOT
from spa_lite.embodied.envs import frames_to_tensor
from spa_lite.embodied.policy import BCPolicy, HistoryBuffer, PolicyConfig, fuse_history
from spa_lite.embodied.results import COLUMNS
from spa_lite.embodied.rollout import cached_encoder, close_process_cached, map_episodes, process_cached
from spa_lite.embodied.engine import (PairStore, Prepared, episode_seeds, frozen_encoder, method_name, parse_seeds,
                                      run_units, snapshot_epochs)
from spa_lite.utils.seed import PAPER_SEEDS
from spa_lite.embodied.suites import Engine, Suite, SuiteBudget, get_suite, suite_names
from spa_lite.utils.device import module_device, resolve_device
from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_csv, atomic_write_json
from spa_lite.utils.validate import check_choice, check_range

CEILING = "state-oracle"
OBS_MODES = ("pixels", "state")


# ----------------------------------------------------------------------------- suites

# The suites live in spa_lite.embodied.suites (one module each, one registry line); get_suite is re-exported here.


def parse_suite_tasks(suite: Suite, tasks) -> list[str]:
    """``"all"`` / the suite's name → every task with an expert; else each name → its short name (a task without
    an expert fails at once, saying why)."""
    if tasks is None or tasks in ("all", suite.name) or tasks in (["all"], [suite.name]):
        return list(suite.runnable)
    items = [t.strip() for t in tasks.split(",") if t.strip()] if isinstance(tasks, str) else list(tasks)
    if not items:
        raise ValueError(f"tasks={tasks!r} must name at least one {suite.name} task; allowed: {list(suite.runnable)} "
                         f"or 'all'")
    out = [suite.resolve(t) for t in items]
    if len(set(out)) != len(out):
        raise ValueError(f"tasks={tasks!r} names a task twice")
    for t in out:
        if t not in suite.runnable:
            suite.expert_id(t, None)  # raises with the reason
    return out


# ----------------------------------------------------------------------------- budgets and config

@dataclass
class SuiteEvalConfig:
    """An evaluation of one encoder on one CortexBench ``mujoco_vc`` suite (DMControl or Adroit)."""

    suite: str = "dmc"
    encoder: str = "random:tiny"  # run folder, checkpoint, "random:<preset>[:<seed>]", "zoo:<release>", "control:pixels8"
    method: str | None = None  # name in the results (default: from the encoder; "state-oracle" in state mode)
    tasks: list[str] | None = None  # None: the suite's tasks with an expert
    demos: int = 100  # expert demonstrations per task (CortexBench: 100)
    episodes: int = 10  # evaluation episodes per (task, seed) (CortexBench: DMC 10, Adroit 25)
    seeds: list[int] = field(default_factory=lambda: list(PAPER_SEEDS))
    epochs: int | None = 100  # BC epochs (VC-1: 100); None: the suite's protocol per task (TriFinger: 100 / 1000)
    batch_size: int = 256
    lr: float = 1e-3
    history: int = 3  # frames fused flare-style (VC-1: 3); the state ceiling uses 1
    eval_every: int | None = 0  # also evaluate every N epochs (VC-1: 5); 0 = after the last epoch only; None: the
    # suite's protocol per task (TriFinger: 5 / 25)
    score: Literal["last", "max"] = "last"
    horizon: int | None = None  # policy steps per evaluation episode (None: the protocol's; shorter for quick checks)
    size: int | None = None  # rendered side in px (None: the encoder's img_size)
    obs_mode: Literal["pixels", "state"] = "pixels"
    demo_seed: int = 0
    demo_min_return: float | None = None  # DMC only: keep demos with at least this return (None: all, as CortexBench)
    workers: int = 2
    budget: str = "custom"
    device: str = "cpu"

    def __post_init__(self) -> None:
        s = get_suite(self.suite)
        self.tasks = parse_suite_tasks(s, self.tasks)
        self.seeds = parse_seeds(self.seeds)
        check_range("demos", self.demos, 1, integer=True)
        check_range("episodes", self.episodes, 1, integer=True)
        for k in ("epochs", "eval_every"):
            if getattr(self, k) is None and getattr(s, k) is None:
                raise ValueError(f"{k}=None means the suite's protocol value, which suite={self.suite!r} does not have; "
                                 f"give a number")
        if self.epochs is not None:
            check_range("epochs", self.epochs, 1, integer=True)
        check_range("batch_size", self.batch_size, 2, integer=True)
        check_range("lr", self.lr, 0, lo_inclusive=False)
        check_range("history", self.history, 1, integer=True)
        if self.eval_every is not None:
            check_range("eval_every", self.eval_every, 0, integer=True)
        check_choice("score", self.score, ("last", "max"))
        if self.score == "max" and any(self.eval_every_for(t) == 0 for t in self.tasks):
            raise ValueError("score='max' needs eval_every > 0 (a running max over periodic evaluations)")
        if self.horizon is not None:
            check_range("horizon", self.horizon, 1, min(s.horizon(t) for t in self.tasks), integer=True)
        if self.size is not None:
            check_range("size", self.size, 8, 1024, integer=True)
        check_choice("obs_mode", self.obs_mode, OBS_MODES)
        check_range("demo_seed", self.demo_seed, 0, integer=True)
        if self.demo_min_return is not None:
            if self.suite != "dmc":
                raise ValueError(f"demo_min_return={self.demo_min_return} is a DMControl option; suite={self.suite!r} "
                                 f"keeps successful demos only")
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

    def horizon_for(self, task: str) -> int:
        return self.horizon if self.horizon is not None else get_suite(self.suite).horizon(task)

    def epochs_for(self, task: str) -> int:
        return self.epochs if self.epochs is not None else get_suite(self.suite).epochs(task)

    def eval_every_for(self, task: str) -> int:
        return self.eval_every if self.eval_every is not None else get_suite(self.suite).eval_every(task)

    def pair_params(self) -> dict:
        """What a (task, seed) record depends on. Not the suite: a task names its suite (the suites' task names
        are disjoint), which also keeps DMControl's records from before the suites shared this code valid."""
        return record_params(self, ("suite", "tasks", "seeds", "workers", "budget", "device"))

    def score_rule(self) -> str:
        return score_rule_text(self.score, self.eval_every)

    def note(self) -> str:
        return f"{get_suite(self.suite).note}; {self.score_rule()}; {self.episodes} episodes; {self.demos} demos"


def config_from_budget(cls, budgets: dict[str, SuiteBudget], budget: str, **overrides):
    check_choice("budget", budget, tuple(budgets))
    b = budgets[budget]
    sized = sorted(k for k in b.config() if k in overrides)
    label = b.name if not sized else f"{b.name}+" + ",".join(sized)
    return cls(**{**b.config(), **overrides, "budget": label})


# ----------------------------------------------------------------------------- demos → policy inputs

def suite_dataset(demos: list[dict], embs: list[torch.Tensor] | None, history: int, obs_mode: str = "pixels",
                  proprio_dim: int = 0, goal: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """All demonstration steps: inputs X [N, F] (fused features ⊕ ``state[:proprio_dim]`` [⊕ the goal frame's
    embedding], or the state) and actions Y [N, A]. A demo may hold one frame and state more than actions (its
    final observation, TriFinger's): the inputs are its first T rows, and with ``goal`` its last frame is the goal
    (CortexBench's move-cube ``goal_cond``: the demo's last frame)."""
    if not demos:
        raise ValueError("demos is empty: behaviour cloning needs at least one demonstration")
    if obs_mode == "pixels" and embs is None:
        raise ValueError("obs_mode='pixels' needs the demos' embeddings")
    xs = []
    for i, d in enumerate(demos):
        n = len(d["actions"])
        st = torch.as_tensor(d["state"], dtype=torch.float32)[:n]
        if obs_mode == "state":
            xs.append(st)
        else:
            parts = [fuse_history(embs[i], history)[:n]]
            if proprio_dim:
                parts.append(st[:, :proprio_dim])
            if goal:
                parts.append(embs[i][-1:].expand(n, -1))
            xs.append(torch.cat(parts, 1))
    ys = [torch.as_tensor(d["actions"], dtype=torch.float32) for d in demos]
    return torch.cat(xs), torch.cat(ys)


# ----------------------------------------------------------------------------- rollouts

@dataclass
class SuiteRolloutSpec:
    """Everything a worker needs to roll out one policy (picklable)."""

    suite: str
    task: str
    size: int
    horizon: int
    policy_config: dict
    policy_state: dict
    encoder: str | None = None  # None: state mode
    history: int = 3
    proprio_dim: int = 0
    device: str = "cpu"


def _env(suite: str, task: str, horizon: int):
    return process_cached((suite, task, horizon), lambda: get_suite(suite).make_env(task, horizon))


def close_cached_envs() -> None:
    for s in suite_names():  # an uncached name is a no-op; no suite is built
        close_process_cached(s)


@torch.no_grad()
def run_suite_episode(spec: SuiteRolloutSpec, episode_seed: int) -> dict[str, Any]:
    """One evaluation episode: its outcome (the suite's score and what it is made of)."""
    env = _env(spec.suite, spec.task, spec.horizon)
    enc = cached_encoder(spec.encoder, spec.device, spec.size) if spec.encoder is not None else None
    policy = BCPolicy(PolicyConfig(**spec.policy_config))
    policy.load_state_dict(spec.policy_state)
    policy.eval()
    buf = HistoryBuffer(spec.history)
    s, done, ret = env.reset(int(episode_seed)), False, 0.0
    goal = None
    suite = get_suite(spec.suite)
    if enc is not None and spec.task in suite.goal_tasks:
        img = suite.goal_frame(env, int(episode_seed), spec.size)  # leaves the env at the episode's start
        goal = enc.forward_features(frames_to_tensor(img[None]).to(module_device(enc)))["cls"][0].cpu()[None]
    while not done:
        st = torch.as_tensor(s)[None]
        if enc is None:
            x = st
        else:
            img = frames_to_tensor(env.render(spec.size)[None]).to(module_device(enc))
            x = buf.push(enc.forward_features(img)["cls"][0].cpu())[None]
            if spec.proprio_dim:
                x = torch.cat([x, st[:, :spec.proprio_dim]], 1)
            if goal is not None:
                x = torch.cat([x, goal], 1)
        a = np.clip(policy(x)[0].numpy(), -1.0, 1.0)
        s, r, done, _ = env.step(a)
        ret += r
    return {"episode_seed": int(episode_seed), **suite.episode_outcome(env, ret)}


def _suite_job(job: tuple[SuiteRolloutSpec, int]) -> dict[str, Any]:
    return run_suite_episode(*job)


# ----------------------------------------------------------------------------- one method

def _upgrade(record: dict, suite: str) -> dict:
    """A DMControl record written before the suites shared this code: its episodes lack ``score`` (return / 10)
    and its demo summary is ``demo_returns``; the numbers are the same."""
    if suite == "dmc":
        for e in record["episodes"]:
            e.setdefault("score", float(e["return"]) / 10.0)
        if "demos" not in record and "demo_returns" in record:
            record["demos"] = record["demo_returns"]
    return record


def _row(cfg: SuiteEvalConfig, s: Suite, task: str, seed: int, episodes: list[dict]) -> dict:
    return {"benchmark": s.benchmark, "suite": s.label, "task": task, "method": cfg.method, "seed": int(seed),
            "value": float(np.mean([e["score"] for e in episodes])), "value_raw": s.raw(episodes), "scale": "0-100",
            "note": cfg.note()}


def run_suite(cfg: SuiteEvalConfig, out_dir: str | Path, demo_root: str | Path = DEMO_ROOT, progress: bool = True,
              experts=None) -> pd.DataFrame:
    """Evaluate ``cfg`` into ``out_dir`` (resumable); returns the long-format results (one row per task, seed)."""
    s = get_suite(cfg.suite)
    out = Path(out_dir)
    encoder, size, fp = frozen_encoder(cfg.encoder if cfg.obs_mode == "pixels" else None, cfg.device, cfg.size)
    expert_ids = {t: s.expert_id(t, experts) for t in cfg.tasks}  # every expert exists before anything renders
    params = {**cfg.pair_params(), "size": size}
    # a (task, seed) record depends on its own task's expert only, so adding a task to a finished run resumes it
    task_params = {t: {**params, "expert": expert_ids[t], "horizon": cfg.horizon_for(t)} for t in cfg.tasks}
    if s.bc is not None:  # a suite with its own protocol records it (DMC / Adroit keep their old hashes)
        for t in cfg.tasks:
            task_params[t].update(bc=s.bc, epochs=cfg.epochs_for(t), eval_every=cfg.eval_every_for(t))
    store = PairStore(out, task_params.__getitem__)
    timings: dict[str, float] = {}
    out.mkdir(parents=True, exist_ok=True)

    def prepare(task, _views) -> Prepared:
        demos = s.demos(cfg, task, size if encoder is not None else None, demo_root, progress, experts)
        embs = None
        if encoder is not None:
            cache = s.demo_path(cfg, task, size, demo_root, experts)
            embs = demo_embeddings(encoder, demos, cache=cache.with_name(cache.stem + f"__features_{fp}.pt"),
                                   progress=progress)
        pdim = s.proprio_dim(task)
        goal = encoder is not None and task in s.goal_tasks
        x, y = suite_dataset(demos, embs, cfg.history_used, cfg.obs_mode, pdim, goal=goal)
        epochs, every = cfg.epochs_for(task), cfg.eval_every_for(task)
        bcc = BCConfig(epochs=epochs, batch_size=cfg.batch_size, lr=cfg.lr, **(s.bc or {}))

        def roll_out(policy_config, policy_state, eps, desc, pool):
            spec = SuiteRolloutSpec(suite=cfg.suite, task=task, size=size, horizon=cfg.horizon_for(task),
                                    policy_config=dataclasses.asdict(policy_config), policy_state=policy_state,
                                    encoder=cfg.encoder if encoder else None, history=cfg.history_used,
                                    proprio_dim=pdim if encoder else 0, device=cfg.device)
            return map_episodes(_suite_job, spec, eps, pool=pool, progress=progress, desc=desc)

        def record(r, _view):
            best = r["best"]
            return {"row": _row(cfg, s, task, r["seed"], best["episodes"]), **store.stamp(task),
                    "bc": {"epochs": bcc.epochs, "samples": int(len(x)), "in_dim": int(x.shape[1]),
                           "loss": r["train"]["losses"]},
                    "curve": [{"epoch": c["epoch"], "mean_score": c["value"]} for c in r["curve"]],
                    "scored_epoch": best["epoch"], "episodes": best["episodes"], "wall_s": r["wall_s"],
                    "demo_seeds": [int(d["episode_seed"]) for d in demos], "demos": s.demo_summary(demos),
                    "environment": environment_info()}

        return Prepared(x, y, bcc, snapshot_epochs(epochs, every), roll_out,
                        lambda res: float(np.mean([e["score"] for e in res])), record, task,
                        f"bc {task} {cfg.obs_mode}")

    pairs = run_units(store, [(t, None) for t in cfg.tasks], cfg.seeds, cfg.episodes, cfg.score, cfg.workers,
                      prepare, device=cfg.device, progress=progress, desc=f"{s.name} [{cfg.method}]",
                      close=close_cached_envs, loaded=lambda k, v: _upgrade(v, s.name), timings=timings)
    if encoder is not None and encoder_fingerprint(encoder) != fp:
        raise RuntimeError(f"the encoder's weights changed during the {s.name} evaluation (it must stay frozen)")
    order = [(t, sd) for t in cfg.tasks for sd in cfg.seeds]
    df = pd.DataFrame([pairs[k]["row"] for k in order], columns=COLUMNS)
    eps = episode_frame(s, cfg.method, {k: pairs[k]["episodes"] for k in order})
    atomic_write_csv(out / "results.csv", df)
    atomic_write_csv(out / "episodes.csv", eps)
    atomic_write_json(out / "result.json", {
        "suite": s.name, "method": cfg.method, "obs_mode": cfg.obs_mode, "budget": cfg.budget,
        "score_rule": cfg.score_rule(), "score": s.score_name,
        "params": {**params, "experts": {t: task_params[t]["expert"] for t in cfg.tasks}, "tasks": cfg.tasks,
                   "seeds": cfg.seeds, "horizons": {t: cfg.horizon_for(t) for t in cfg.tasks}},
        "per_task_mean": {t: {"mean": float(df[df.task == t].value.mean()), "std": float(df[df.task == t].value.std(ddof=1))
                              if len(cfg.seeds) > 1 else 0.0, "seeds": len(cfg.seeds)} for t in cfg.tasks},
        "mean": float(df["value"].mean()),
        "demo_seeds": {t: pairs[(t, cfg.seeds[0])]["demo_seeds"] for t in cfg.tasks},
        "demos": {t: pairs[(t, cfg.seeds[0])]["demos"] for t in cfg.tasks},
        "episode_seeds": {str(sd): episode_seeds(sd, cfg.episodes) for sd in cfg.seeds},
        "encoder_fingerprint": fp, "timings": timings, "environment": environment_info()})
    return df


def episode_frame(s: Suite, method: str, episodes: dict[tuple[str, int], list[dict]]) -> pd.DataFrame:
    cols = ["task", "method", "seed", "episode", "episode_seed", *s.episode_columns, "score"]
    rows = [{"task": task, "method": method, "seed": int(seed), "episode": int(r["episode_seed"]) - int(seed),
             **{k: r[k] for k in (*s.episode_columns, "score", "episode_seed")}}
            for (task, seed), eps in episodes.items() for r in eps]
    return pd.DataFrame(rows, columns=cols)


# ----------------------------------------------------------------------------- several methods

def suite_configs(cls, budgets, encoders, budget: str = "default", ceiling: bool = True, **overrides) -> list:
    from spa_lite.embodied.compare import check_encoders

    encoders = [encoders] if isinstance(encoders, str) else list(encoders)
    for k in ("obs_mode", "encoder", "method"):
        if k in overrides:
            raise ValueError(f"{k}= is set per method by the comparison; remove it from the options")
    cfgs = [config_from_budget(cls, budgets, budget, encoder=e, **overrides) for e in encoders]
    names = [c.method for c in cfgs]
    if len(set(names)) != len(names):
        raise ValueError(f"encoders={encoders!r} give duplicate method names {names}")
    if encoders:
        check_encoders(encoders, [overrides["size"]] if overrides.get("size") else ())
    if ceiling:
        cfgs.append(config_from_budget(cls, budgets, budget, obs_mode="state", **overrides))
    if not cfgs:
        raise ValueError("encoders=[] with ceiling=False: nothing to evaluate")
    return cfgs


def score_intervals(episodes: pd.DataFrame, n_boot: int = 2000, level: float = 0.95, seed: int = 0) -> dict:
    """Per method: the mean score over tasks with a two-level bootstrap interval (training seeds, then episodes
    within a seed; :func:`spa_lite.embodied.stats.hierarchical_bootstrap`); per pair of methods: the **paired**
    difference (same task, training seed and episode seed — the design pairs them) with its interval and verdict."""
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
                                       "unit": "points of the mean score (0-100) over tasks"})
    return out


def run_suite_comparison(cls, budgets, encoders, out_dir: str | Path, budget: str = "default", ceiling: bool = True,
                         demo_root: str | Path = DEMO_ROOT, progress: bool = True, experts=None, **overrides) -> dict:
    """Evaluate ``encoders`` (+ the state ceiling) on a suite's budget into ``out_dir/<method>/`` (resumable);
    ``out_dir`` gets every method's ``results.csv`` / ``episodes.csv`` and a ``result.json`` with the per-task
    mean ± std over seeds, each method's gap to the ceiling and the paired intervals."""
    from spa_lite.embodied.compare import run_methods

    cfgs = suite_configs(cls, budgets, encoders, budget, ceiling, **overrides)
    s = get_suite(cfgs[0].suite)
    out = Path(out_dir)
    t0 = time.time()
    df, episodes, walls = run_methods([(c.method, lambda d, c=c: run_suite(c, d, demo_root=demo_root,
                                                                            progress=progress, experts=experts))
                                       for c in cfgs], out)
    tm = df.groupby(["method", "task"], sort=False)["value"].agg(["mean", "std"]).reset_index()
    means = df.groupby("method", sort=False)["value"].mean()
    params = {c.method: json.loads((out / c.method / "result.json").read_text())["params"] for c in cfgs}
    summary = {"benchmark": s.benchmark, "suite": s.label, "score": s.score_name,
               "budget": cfgs[0].budget, "params": params, "per_task": {m: {r.task: {"mean": float(r.mean), "std": float(r.std)}
                                                          for r in tm[tm.method == m].itertuples()} for m in means.index},
               "mean": {m: float(v) for m, v in means.items()},
               "gap_to_ceiling": ({m: float(means[CEILING] - v) for m, v in means.items() if m != CEILING}
                                  if ceiling else None),
               "intervals": score_intervals(episodes),
               "interval_method": "two-level bootstrap (training seeds, then episodes), paired for differences",
               "wall_s": {**walls, "total": round(time.time() - t0, 1)}, "environment": environment_info()}
    atomic_write_json(out / "result.json", summary)
    return summary


@dataclass
class SuiteCLIArgs(RunFlags, SizeFlags, ReadoutFlags):
    """The flags of one CortexBench suite's CLI (``python -m spa_lite.embodied.dmc_eval`` / ``adroit_eval`` /
    ``trifinger_eval``): the shared embodied flags (:mod:`spa_lite.embodied.cli_flags`) and the suites' own; each
    size left unset is the budget's."""

    encoders: tuple[str, ...] = ("random:tiny",)
    """encoder specs (run folder, zoo:NAME, timm:NAME, random:PRESET, control:pixels8, ...), space-separated"""
    out: str | None = None
    """output folder (unset: results/SUITE/default)"""
    epochs: int | None = None
    """BC epochs (unset: the budget's)"""
    eval_every: int | None = None
    """evaluate every N epochs, 0 = the last only (unset: the budget's)"""
    score: str | None = None
    """last (last epoch) | max (running max over periodic evaluations) (unset: the budget's)"""
    demo_min_return: float | None = None
    """DMControl: keep only demos with at least this return (unset: all, as CortexBench)"""
    no_ceiling: bool = False
    """leave out the privileged-state policy (the ceiling)"""
    experts: str | None = None
    """shipped experts folder (unset: data/experts)"""


@dataclass
class AnySuiteCLIArgs(SuiteCLIArgs):
    """:class:`SuiteCLIArgs` with the suite named (``python -m spa_lite.embodied.cortexbench_eval``)."""

    suite: str = "dmc"
    """a registered suite (spa_lite.embodied.suites): dmc | adroit | trifinger | ..."""


SIZE_FLAGS = ("tasks", "demos", "episodes", "epochs", "eval_every", "horizon", "size", "seeds", "score",
              "demo_min_return")


def run_suite_cli(a: SuiteCLIArgs, run_comparison: Callable, default_out: str) -> int:
    """Run parsed flags through ``run_comparison``; prints the per-task table and each pair's verdict (a
    ValueError / FileNotFoundError propagates: :func:`~spa_lite.embodied.cli_flags.run_cli` reports it)."""
    from spa_lite.embodied.controls import readout_specs

    kw = given(a, SIZE_FLAGS)
    s = run_comparison(readout_specs(list(a.encoders), a.readout), out_dir(a, default_out), a.budget,
                       ceiling=not a.no_ceiling, demo_root=a.demo_root, experts=a.experts, workers=a.workers,
                       device=a.device, **kw)
    rows = {m: {**{t: f"{v['mean']:.1f}" for t, v in per.items()}, "mean": f"{s['mean'][m]:.1f}"}
            for m, per in s["per_task"].items()}
    print(pd.DataFrame(rows).T.to_string())
    for d in s["intervals"]["differences"]:
        print(d["verdict"])
    return 0


def suite_main(argv, prog: str, description: str, run_comparison: Callable, default_out: str) -> int:
    """The shared CLI of :mod:`spa_lite.embodied.dmc_eval`, ``adroit_eval`` and ``trifinger_eval``: the
    :class:`SuiteCLIArgs` tree parsed by tyro (a refused command line: one ``error:`` line, status 2)."""
    return run_cli(SuiteCLIArgs, argv, prog, description, lambda a: run_suite_cli(a, run_comparison, default_out))


# ----------------------------------------------------------------------------- any registered suite by name

def config_factory(suite: str) -> Callable[..., SuiteEvalConfig]:
    """``**fields → SuiteEvalConfig`` of ``suite``, its protocol defaults (``Suite.defaults``) beneath the fields:
    the same config, and so the same record hashes, as the suite's own ``*EvalConfig`` class."""
    s = get_suite(suite)

    def make(**kw) -> SuiteEvalConfig:
        return SuiteEvalConfig(**{**s.defaults, "suite": suite, **kw})

    make.__name__ = f"{suite}_config"
    return make


def suite_config(suite: str, budget: str = "default", **overrides) -> SuiteEvalConfig:
    """One method's evaluation config of ``suite`` at a named budget."""
    return config_from_budget(config_factory(suite), get_suite(suite).budgets, budget, **overrides)


def compare(suite: str, encoders, out_dir: str | Path, budget: str = "default", ceiling: bool = True,
            demo_root: str | Path = DEMO_ROOT, progress: bool = True, experts=None, **overrides) -> dict:
    """Evaluate ``encoders`` (+ the state ceiling) on any registered suite (:mod:`spa_lite.embodied.suites`)."""
    return run_suite_comparison(config_factory(suite), get_suite(suite).budgets, encoders, out_dir, budget, ceiling,
                                demo_root, progress, experts, **overrides)


def engine(suite: str) -> Engine:
    """How ``spa-lite eval`` runs a suite of this engine (:func:`spa_lite.embodied.suites.get_engine`), by its
    registry name."""
    get_suite(suite)  # a suite of this engine, or refused naming the allowed ones

    def run(encoders, out, budget, ceiling, demo_root, progress, **sizes):
        return compare(suite, encoders, out, budget, ceiling=ceiling, demo_root=demo_root, progress=progress,
                       **sizes)

    return Engine(suite, lambda: SuiteEvalConfig, run, __name__)


def main(argv: list[str] | None = None) -> int:
    """``python -m spa_lite.embodied.cortexbench_eval --suite NAME [the suite CLI's flags]``."""
    import functools

    def body(a: AnySuiteCLIArgs) -> int:
        s = get_suite(a.suite)
        return run_suite_cli(a, functools.partial(compare, s.name), f"results/{s.name}/default")

    return run_cli(AnySuiteCLIArgs, argv, "python -m spa_lite.embodied.cortexbench_eval",
                   "any registered suite (CortexBench protocol) on frozen encoders + the state ceiling", body)


__all__ = ["config_factory", "suite_config", "compare", "engine", "main", "Suite", "get_suite", "parse_suite_tasks", "SuiteBudget", "SuiteEvalConfig", "config_from_budget",
           "suite_dataset", "SuiteRolloutSpec", "run_suite_episode", "run_suite", "episode_frame", "suite_configs",
           "score_intervals", "run_suite_comparison", "close_cached_envs", "suite_main", "run_suite_cli", "SuiteCLIArgs",
           "AnySuiteCLIArgs", "CEILING", "OBS_MODES"]


if __name__ == "__main__":
    raise SystemExit(main())
