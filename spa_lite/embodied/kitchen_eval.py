"""Franka Kitchen with a frozen encoder: the SPA paper's R3M-style behaviour cloning, per (task, view, seed).

The paper (Appendix B) follows R3M / Voltron on Franka Kitchen: five tasks, two camera views, three
seeds, 25 demonstrations, "a 2-layer MLP with hidden sizes [256, 256] preceded by a BatchNorm". The
rest is R3M's evaluation code (``r3meval``, read for this module; nothing copied), which SPA's release
runs with ``num_demos=25 proprio=9``:

* input: the frozen encoder's feature of the current frame (no frame history) followed by the 9 robot
  joint positions (``proprio=9``); the policy is BatchNorm → Linear(256) → tanh → Linear(256) → tanh →
  Linear(9), the last layer's init scaled by 0.01, the mean action at evaluation (R3M's FCNetwork /
  GaussianMLP);
* training: MSE on the actions, Adam lr 1e-3, batch 32, 20,000 gradient steps; R3M evaluates every
  1,000 steps on 50 rollouts and reports the maximum (``score="max", eval_every=1000``: the ``paper``
  budget). Our ``steps`` are converted to whole epochs over the demonstration steps (recorded);
* the episode seed of evaluation episode ``e`` of training seed ``s`` is ``s + e`` (the kit's VC-1
  convention; R3M seeds a whole evaluation with ``seed + epoch``), so every encoder sees the same
  episodes (the paired design of :mod:`spa_lite.embodied.runner`).

Environment, views, experts and demonstrations: :mod:`spa_lite.embodied.kitchen` (FrankaKitchen-v1 with
R3M's random start, R3M's ``left_cap2`` / ``right_cap2`` cameras as free cameras, scripted DLS-IK experts;
demonstration ``k`` of demo seed ``d`` comes from episode seed 1e6 + 1e4·d + k, only successful ones kept —
independent of the view, so both views' demos are the same episodes). Success (``success``):
``"completed"`` (default) — FrankaKitchen-v1's rule ``||q - goal|| < 0.3`` held at some step (v1's
``episode_task_completions``); ``"final"`` — at the last step; ``"r3m"`` — R3M's "within 15 % of the
joint range of its goal for more than 5 steps". All three are recorded for every episode.

The **state ceiling** (``obs_mode="state"``): the same policy and training on the privileged state
(:meth:`~spa_lite.embodied.kitchen.KitchenEnv.state`: every joint position, the robot's joint velocities,
the desk position) — what behaviour cloning from these demos reaches at all. It sees no camera, so it is
trained and evaluated once per (task, seed) and its episodes are counted under each view (the same
episode seeds), which pairs it with every view's episodes. The **blind control** (``obs_mode="proprio"``,
method ``control-blind``): the same policy on the 9 joint positions alone — no image. The kitchen's start
varies little (joints ±2.5 % of their range, the desk ±10 cm), so an open-loop-like policy from the joint
positions can already solve some tasks; an encoder's number means something only above this row. Both rows count the
same episodes under each view, so in the unit bootstrap their own intervals are narrower than they should be
(by up to √2: the two views' units are one sample); paired differences against a pixel method are unaffected
in their pairing (the same episode seeds in every unit). Diagnostics of the ceiling (issue 30;
``docs/notes/kitchen_ceiling.md``, ``scripts/kitchen_ceiling.py``), all off by default: ``demo_noise`` (DART demos),
``randomize=False`` (v1's fixed start), ``eval_horizon``, ``time_input`` (the phase t / horizon as an input).

Output of :func:`run_kitchen` (one method; resumable like :func:`spa_lite.embodied.runner.run_embodied`):
``pairs/<task>__<view>__seed<seed>.json`` per finished (task, view, seed) (written atomically; a rerun skips
them; other parameters raise), ``results.csv`` (long format with a ``view`` column, "Left"/"Right" as the
paper's ``data/paper/appx_fk.csv``; :mod:`spa_lite.paper.metrics` reads it as it reads the paper's
table), ``episodes.csv`` (one row per episode, with ``view``) and ``result.json``.
:func:`run_kitchen_comparison` runs several encoders and the ceiling on one budget into one folder, with
the two-level bootstrap intervals and paired differences of :mod:`spa_lite.embodied.compare` over the 10
(task, view) units, and the paper's Franka Kitchen means beside ours.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import pandas as pd
import torch

from spa_lite.embodied.bc import BCConfig, demo_embeddings, encoder_fingerprint
from spa_lite.embodied.budgets import Budget, budget_power, check_seed_spacing, power_line, record_params, score_rule_text
from spa_lite.embodied.cli_flags import ReadoutFlags, RunFlags, SizeFlags, given, out_dir, run_cli
from spa_lite.embodied.demos import DEMO_ROOT
from spa_lite.embodied.envs import frames_to_tensor
from spa_lite.embodied.kitchen import (KITCHEN_TASKS, KITCHEN_VIEWS, MAX_HORIZON, KitchenEnv, check_horizon,
                                       collect_demos, demo_cache_path, resolve_kitchen_task)
from spa_lite.embodied.policy import BCPolicy, PolicyConfig
from spa_lite.embodied.results import COLUMNS
from spa_lite.embodied.rollout import cached_encoder, close_process_cached, map_episodes, process_cached
from spa_lite.embodied.engine import (PairStore, Prepared, episode_seeds, frozen_encoder, method_name, parse_seeds,
                                      run_units)
from spa_lite.embodied.stats import EPISODE_COLUMNS
from spa_lite.utils.device import module_device, resolve_device
from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_csv, atomic_write_json, read_json
from spa_lite.utils.validate import check_bool, check_choice, check_range

BENCHMARK = "franka-kitchen"
SUITE = "franka-kitchen-lite"
VIEW_LABEL = {"left_cap2": "Left", "right_cap2": "Right"}  # the paper's appx_fk.csv view column
CEILING = "state-oracle"
CEILING_LABEL = "state ceiling (privileged kitchen state)"
BLIND = "control-blind"  # the 9 joint positions only: what the policy does without any image
OBS_MODES = ("pixels", "state", "proprio")
SUCCESS_KEYS = {"completed": "success_any", "final": "success_final", "r3m": "success_r3m"}
KITCHEN_COLUMNS = COLUMNS[:5] + ["view"] + COLUMNS[5:]
KITCHEN_EPISODE_COLUMNS = EPISODE_COLUMNS[:1] + ["view"] + EPISODE_COLUMNS[1:] + ["success_final", "success_r3m"]


def parse_kitchen_tasks(tasks) -> list[str]:
    """``"all"`` / ``["all"]`` → the five; else each name (short or R3M id) → its short name."""
    if tasks is None or tasks == "all" or tasks == ["all"]:
        return list(KITCHEN_TASKS)
    items = [t.strip() for t in tasks.split(",")] if isinstance(tasks, str) else list(tasks)
    if not items:
        raise ValueError(f"tasks={tasks!r} must name at least one Franka Kitchen task; allowed: {list(KITCHEN_TASKS)} "
                         f"or 'all'")
    out = [resolve_kitchen_task(t).name for t in items]
    if len(set(out)) != len(out):
        raise ValueError(f"tasks={tasks!r} names a task twice")
    return out


def parse_views(views) -> list[str]:
    if views is None or views == "both" or views == ["both"]:
        return list(KITCHEN_VIEWS)
    items = [v.strip() for v in views.split(",")] if isinstance(views, str) else list(views)
    if not items or len(set(items)) != len(items):
        raise ValueError(f"views={views!r} must be distinct names from {list(KITCHEN_VIEWS)} (or 'both')")
    for v in items:
        check_choice("views", v, KITCHEN_VIEWS)
    return items


KitchenBudget = Budget  # the one budget concept (spa_lite.embodied.budgets)


KITCHEN_BUDGETS: dict[str, Budget] = {b.name: b for b in (
    Budget("smoke", tasks=("slide-door",), views=("left_cap2",), demos=2, episodes=2, seeds=(100,), steps=100, eval_every=0, score="last",
           purpose="one task and view, 2 demos, 2 episodes, 100 BC steps: seconds; resolves nothing"),
    Budget("default", tasks=tuple(KITCHEN_TASKS), views=KITCHEN_VIEWS, demos=25, episodes=10, seeds=(100, 200, 300), steps=5000, eval_every=0, score="last",
           purpose="the paper's 5 tasks x 2 views x 3 seeds and 25 demos; 10 episodes per (task, view, seed) "
                   "and 5,000 BC steps scored at the last step (CPU-sized)"),
    Budget("paper", tasks=tuple(KITCHEN_TASKS), views=KITCHEN_VIEWS, demos=25, episodes=50, seeds=(100, 200, 300), steps=20000, eval_every=1000, score="max",
           purpose="R3M's: 20,000 BC steps, 50 rollouts every 1,000 steps, the maximum reported"),
)}


def get_kitchen_budget(name: str) -> Budget:
    check_choice("budget", name, tuple(KITCHEN_BUDGETS))
    return KITCHEN_BUDGETS[name]


@dataclass
class KitchenEvalConfig:
    """A Franka Kitchen evaluation of one encoder (R3M's protocol as the SPA paper states it)."""

    encoder: str = "random:tiny"  # run folder, checkpoint, "random:<preset>[:<seed>]", "zoo:<release>", "control:pixels8"
    method: str | None = None  # name in the results (default: from the encoder spec; "state-oracle" in state mode)
    tasks: list[str] = field(default_factory=lambda: list(KITCHEN_TASKS))  # the paper's five ("all")
    views: list[str] = field(default_factory=lambda: list(KITCHEN_VIEWS))  # left_cap2, right_cap2 ("both")
    demos: int = 25  # successful expert demonstrations per task (paper: 25)
    episodes: int = 50  # evaluation episodes per (task, view, seed) (R3M: 50)
    seeds: list[int] = field(default_factory=lambda: [100, 200, 300])  # training seeds (paper: three)
    steps: int = 20000  # BC gradient steps (R3M: 20,000), rounded to whole epochs
    batch_size: int = 32  # (R3M: 32)
    lr: float = 1e-3  # Adam (R3M: 1e-3)
    hidden: int = 256  # (paper: [256, 256])
    layers: int = 2
    activation: Literal["tanh", "relu"] = "tanh"  # R3M's FCNetwork default nonlinearity
    proprio: bool = True  # append the 9 robot joint positions (R3M: proprio=9)
    eval_every: int = 0  # also evaluate every N BC steps (R3M: 1000); 0 = after the last step only
    score: Literal["last", "max"] = "last"  # the last evaluation, or the maximum over evaluations (R3M)
    success: Literal["completed", "final", "r3m"] = "completed"  # which success rule is scored (all recorded)
    horizon: int | None = None  # steps per episode (None: each task's, kitchen.KITCHEN_TASKS)
    size: int | None = None  # rendered side in px (None: the encoder's img_size)
    obs_mode: Literal["pixels", "state", "proprio"] = "pixels"  # "state": the ceiling; "proprio": the blind control
    demo_seed: int = 0  # demonstration seed family
    # Diagnostics of the state ceiling (issue 30; docs/notes/kitchen_ceiling.md), off by default and left out of a
    # record's identity while off, so every earlier record stays valid:
    demo_noise: float = 0.0  # DART: demos execute the expert's action + N(0, demo_noise²) (labels stay the expert's)
    randomize: bool = True  # R3M's random start (False: v1's fixed start, demos and evaluation alike)
    eval_horizon: int | None = None  # evaluation episode length (None: the demos' horizon, ``horizon_of``)
    time_input: bool = False  # append the step's phase t / horizon_of(task) to the policy input
    workers: int = 2  # rollout / training processes (spawn)
    budget: str = "custom"  # label: the named budget the sizes came from
    device: str = "cpu"  # frozen encoder and BC training; not part of a result's identity

    @classmethod
    def from_budget(cls, budget: str, **overrides) -> "KitchenEvalConfig":
        b = get_kitchen_budget(budget)
        sized = sorted(k for k in b.config() if k in overrides)
        label = b.name if not sized else f"{b.name}+" + ",".join(sized)
        return cls(**{**b.config(), **overrides, "budget": label})

    def __post_init__(self) -> None:
        self.tasks = parse_kitchen_tasks(self.tasks)
        self.views = parse_views(self.views)
        self.seeds = parse_seeds(self.seeds)
        check_range("demos", self.demos, 1, integer=True)
        check_range("episodes", self.episodes, 1, integer=True)
        check_range("steps", self.steps, 1, integer=True)
        check_range("batch_size", self.batch_size, 2, integer=True)
        check_range("lr", self.lr, 0, lo_inclusive=False)
        check_range("hidden", self.hidden, 1, integer=True)
        check_range("layers", self.layers, 1, integer=True)
        check_choice("activation", self.activation, ("tanh", "relu"))
        check_range("eval_every", self.eval_every, 0, integer=True)
        check_choice("score", self.score, ("last", "max"))
        if self.score == "max" and self.eval_every == 0:
            raise ValueError("score='max' needs eval_every > 0 (a maximum over periodic evaluations)")
        check_choice("success", self.success, tuple(SUCCESS_KEYS))
        if self.horizon is not None:
            check_range("horizon", self.horizon, 1, MAX_HORIZON, integer=True)
        if self.size is not None:
            check_range("size", self.size, 8, 1024, integer=True)
        check_choice("obs_mode", self.obs_mode, OBS_MODES)
        check_range("demo_seed", self.demo_seed, 0, integer=True)
        check_range("demo_noise", self.demo_noise, 0.0, 1.0)
        check_bool("randomize", self.randomize)
        check_bool("time_input", self.time_input)
        if self.eval_horizon is not None:
            check_range("eval_horizon", self.eval_horizon, 1, MAX_HORIZON, integer=True)
        check_range("workers", self.workers, 1, 64, integer=True)
        self.device = str(resolve_device(self.device))
        if self.method is None:
            self.method = {"state": CEILING, "proprio": BLIND}.get(self.obs_mode) or method_name(self.encoder)
        check_seed_spacing(self.seeds, self.episodes)
        if max(self.seeds) + self.episodes > 1_000_000:
            raise ValueError(f"seeds + episodes must stay below the demo seeds (1e6); got seeds={self.seeds}")

    def horizon_of(self, task: str) -> int:
        """The demonstrations' episode length (and the evaluation's unless ``eval_horizon``)."""
        return check_horizon(self.horizon, resolve_kitchen_task(task))

    def eval_horizon_of(self, task: str) -> int:
        return self.eval_horizon if self.eval_horizon is not None else self.horizon_of(task)

    def pair_params(self) -> dict:
        """What a record depends on; the diagnostic fields only when set (so earlier records keep their hash)."""
        return record_params(self, ("tasks", "views", "seeds", "workers", "budget", "device"),
                             unless_set={"demo_noise": 0.0, "randomize": True, "eval_horizon": None,
                                         "time_input": False})

    def score_rule(self) -> str:
        return score_rule_text(self.score, self.eval_every, unit="steps", protocol="R3M")

    def note(self) -> str:
        return f"success {self.success}; {self.score_rule()}; {self.episodes} episodes; {self.demos} demos"

    def bc_config(self, n_samples: int) -> tuple[BCConfig, list[int]]:
        """The BC config (``steps`` as whole epochs over ``n_samples``) and the epochs to evaluate at."""
        per_epoch = math.ceil(n_samples / self.batch_size)
        epochs = max(1, round(self.steps / per_epoch))
        keep = sorted({max(1, round(s / per_epoch)) for s in range(self.eval_every, self.steps, self.eval_every)}
                      - {epochs}) if self.eval_every else []
        return BCConfig(epochs=epochs, batch_size=self.batch_size, lr=self.lr, hidden=self.hidden,
                        layers=self.layers, activation=self.activation), keep


# ----------------------------------------------------------------------------- demos → policy inputs

def kitchen_demos(cfg: KitchenEvalConfig, task: str, view: str | None, size: int, demo_root, progress: bool) -> list[dict]:
    """The task's demos (rendered from ``view``; ``None``: unrendered, the state ceiling's), cached under ``demo_root``."""
    try:
        return collect_demos(task, view, n=cfg.demos, size=size, seed=cfg.demo_seed, horizon=cfg.horizon_of(task),
                             root=demo_root, progress=progress, noise=cfg.demo_noise, randomize=cfg.randomize)
    except RuntimeError as e:
        raise ValueError(f"demos={cfg.demos}, horizon={cfg.horizon_of(task)}: {e}; allowed: fewer demos or a longer "
                         f"horizon (at most {MAX_HORIZON})") from None


def policy_inputs(demo: dict, emb: torch.Tensor | None, proprio: bool, obs_mode: str = "pixels") -> torch.Tensor:
    """One demo's policy inputs [T, F]: features (+ the 9 joint positions) for pixels, the privileged state for
    ``obs_mode="state"``, the 9 joint positions alone for ``"proprio"`` (the blind control)."""
    if obs_mode == "state":
        return torch.as_tensor(demo["state"], dtype=torch.float32)
    if obs_mode == "proprio":
        return torch.as_tensor(demo["proprio"], dtype=torch.float32)
    if not proprio:
        return emb
    return torch.cat([emb, torch.as_tensor(demo["proprio"], dtype=torch.float32)], dim=1)


def time_feature(t, horizon: int) -> torch.Tensor:
    """The phase input of ``time_input``: step ``t`` (int or [T] tensor) / the demos' ``horizon``, as [T, 1]."""
    return (torch.as_tensor(t, dtype=torch.float32).reshape(-1, 1) / float(horizon))


def kitchen_dataset(demos: list[dict], embs: list[torch.Tensor] | None, proprio: bool,
                    obs_mode: str = "pixels", time_horizon: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """All demo steps: inputs [N, F] (+ the phase column when ``time_horizon``) and actions [N, 9]."""
    if obs_mode == "pixels" and embs is None:
        raise ValueError("obs_mode='pixels' needs the demos' embeddings")
    xs = [policy_inputs(d, None if embs is None else embs[i], proprio, obs_mode) for i, d in enumerate(demos)]
    if time_horizon is not None:
        xs = [torch.cat([x, time_feature(torch.arange(len(x)), time_horizon)], dim=1) for x in xs]
    ys = [torch.as_tensor(d["actions"], dtype=torch.float32) for d in demos]
    return torch.cat(xs), torch.cat(ys)


# ----------------------------------------------------------------------------- rollouts

@dataclass
class KitchenRolloutSpec:
    """Everything a worker needs to roll out one kitchen policy (picklable)."""

    task: str
    view: str | None  # None: no image (state or proprio mode)
    size: int
    horizon: int
    policy_config: dict
    policy_state: dict
    encoder: str | None = None
    proprio: bool = True
    obs_mode: str = "pixels"
    device: str = "cpu"
    randomize: bool = True  # R3M's random start (False: v1's fixed start)
    time_horizon: int | None = None  # append t / time_horizon to the input (``time_input``)


def _kitchen_env(task: str, randomize: bool = True) -> KitchenEnv:
    return process_cached(("kitchen", task, bool(randomize)), lambda: KitchenEnv(task, randomize=randomize))


def close_kitchen_cached() -> None:
    close_process_cached("kitchen")


@torch.no_grad()
def run_kitchen_one(spec: KitchenRolloutSpec, episode_seed: int) -> dict[str, Any]:
    """One evaluation episode: ``success_any`` (v1's completion at some step), ``success_final``,
    ``success_r3m`` (R3M's rule), ``first_success_step`` (−1: never)."""
    env = _kitchen_env(spec.task, spec.randomize)
    enc = cached_encoder(spec.encoder, spec.device, spec.size) if spec.view is not None else None
    policy = BCPolicy(PolicyConfig(**spec.policy_config))
    policy.load_state_dict(spec.policy_state)
    policy.eval()
    proprio = env.reset(int(episode_seed))
    first, n_r3m = -1, 0
    for t in range(spec.horizon):
        if spec.obs_mode == "state":
            x = torch.as_tensor(env.state())[None]
        elif spec.obs_mode == "proprio":
            x = torch.as_tensor(proprio)[None]
        else:
            img = frames_to_tensor(env.render(spec.view, spec.size)[None]).to(module_device(enc))
            x = enc.forward_features(img)["cls"].cpu()
            if spec.proprio:
                x = torch.cat([x, torch.as_tensor(proprio)[None]], dim=1)
        if spec.time_horizon is not None:
            x = torch.cat([x, time_feature(t, spec.time_horizon)], dim=1)
        proprio, done, info = env.step(policy(x)[0].numpy())
        n_r3m += bool(info["r3m_solved"])
        if done and first < 0:
            first = t
    return {"episode_seed": int(episode_seed), "success_any": bool(env.success), "success_final": bool(env.solved),
            "success_r3m": n_r3m > 5, "first_success_step": int(first)}


def _kitchen_job(job: tuple[KitchenRolloutSpec, int]) -> dict[str, Any]:
    return run_kitchen_one(*job)


# ----------------------------------------------------------------------------- one method

def _row(cfg: KitchenEvalConfig, task: str, view: str, seed: int, successes: int) -> dict:
    return {"benchmark": BENCHMARK, "suite": SUITE, "task": task, "method": cfg.method, "seed": int(seed),
            "view": VIEW_LABEL[view], "value": 100.0 * successes / cfg.episodes,
            "value_raw": f"{successes}/{cfg.episodes}", "scale": "percent", "note": cfg.note()}


def run_kitchen(cfg: KitchenEvalConfig, out_dir: str | Path, demo_root: str | Path = DEMO_ROOT,
                progress: bool = True) -> pd.DataFrame:
    """Evaluate ``cfg`` into ``out_dir`` (resumable); returns the long-format results (one row per task, view, seed)."""
    out = Path(out_dir)
    encoder, size, fp = frozen_encoder(cfg.encoder if cfg.obs_mode == "pixels" else None, cfg.device, cfg.size)
    store = PairStore(out, {**cfg.pair_params(), "size": size})
    key = SUCCESS_KEYS[cfg.success]
    timings: dict[str, float] = {}
    out.mkdir(parents=True, exist_ok=True)

    def prepare(task, views) -> Prepared:
        view = views[0] if encoder is not None else None  # a unit without images trains once for every view
        demos = kitchen_demos(cfg, task, view, size, demo_root, progress)
        embs = None
        if encoder is not None:
            cache = demo_cache_path(demo_root, task, view, size, cfg.demos, cfg.demo_seed, cfg.horizon_of(task),
                                    cfg.demo_noise, cfg.randomize)
            embs = demo_embeddings(encoder, demos, cache=cache.with_name(cache.stem + f"__features_{fp}.pt"),
                                   progress=progress)
        x, y = kitchen_dataset(demos, embs, cfg.proprio, cfg.obs_mode,
                               cfg.horizon_of(task) if cfg.time_input else None)
        bcc, keep = cfg.bc_config(len(x))
        per_epoch = math.ceil(len(x) / bcc.batch_size)

        def roll_out(policy_config, policy_state, eps, desc, pool):
            spec = KitchenRolloutSpec(task=task, view=view, size=size, horizon=cfg.eval_horizon_of(task),
                                      policy_config=dataclasses.asdict(policy_config),
                                      policy_state=policy_state, encoder=cfg.encoder if encoder else None,
                                      proprio=cfg.proprio, obs_mode=cfg.obs_mode, device=cfg.device,
                                      randomize=cfg.randomize,
                                      time_horizon=cfg.horizon_of(task) if cfg.time_input else None)
            return map_episodes(_kitchen_job, spec, eps, pool=pool, progress=progress, desc=desc)

        def record(r, v):
            best, seed = r["best"], r["seed"]
            return {"row": _row(cfg, task, v, seed, best["value"]), **store.stamp(task),
                    "bc": {"epochs": bcc.epochs, "steps": bcc.epochs * per_epoch, "samples": int(len(x)),
                           "in_dim": int(x.shape[1]), "loss": r["train"]["losses"]},
                    "curve": [{"epoch": c["epoch"], "steps": c["epoch"] * per_epoch,
                               "success_rate": 100.0 * c["value"] / cfg.episodes} for c in r["curve"]],
                    "scored_epoch": best["epoch"], "episodes": best["episodes"], "wall_s": r["wall_s"],
                    "demo_seeds": [int(d["episode_seed"]) for d in demos],
                    "environment": environment_info()}

        label = f"{task} {view or cfg.obs_mode}"
        return Prepared(x, y, bcc, keep, roll_out, lambda res: sum(e[key] for e in res), record, label,
                        f"bc {label}")

    # a unit of training: (task, [view]) for pixels; (task, every view) without images, whose records go under
    # every view
    units = [(t, [v]) for t in cfg.tasks for v in cfg.views] if encoder is not None else \
        [(t, list(cfg.views)) for t in cfg.tasks]
    pairs = run_units(store, units, cfg.seeds, cfg.episodes, cfg.score, cfg.workers, prepare, device=cfg.device,
                      progress=progress, desc=f"kitchen [{cfg.method}]", close=close_kitchen_cached, timings=timings)
    if encoder is not None and encoder_fingerprint(encoder) != fp:
        raise RuntimeError("the encoder's weights changed during the kitchen evaluation (it must stay frozen)")
    order = [(t, v, s) for t in cfg.tasks for v in cfg.views for s in cfg.seeds]
    df = pd.DataFrame([pairs[k]["row"] for k in order], columns=KITCHEN_COLUMNS)
    eps = kitchen_episode_frame(cfg.method, {k: pairs[k]["episodes"] for k in order}, key)
    atomic_write_csv(out / "results.csv", df)
    atomic_write_csv(out / "episodes.csv", eps)
    atomic_write_json(out / "result.json", {
        "method": cfg.method, "obs_mode": cfg.obs_mode, "budget": cfg.budget, "score_rule": cfg.score_rule(),
        "success_rule": cfg.success, "params": {**store.params(), "tasks": cfg.tasks, "views": cfg.views, "seeds": cfg.seeds},
        "per_task_view_mean": {f"{t}/{VIEW_LABEL[v]}": float(df[(df.task == t) & (df.view == VIEW_LABEL[v])].value.mean())
                               for t in cfg.tasks for v in cfg.views},
        "mean": float(df["value"].mean()),
        "success_rates_by_rule": {r: float(100.0 * eps[k].mean()) for r, k in SUCCESS_KEYS.items()},
        "demo_seeds": {t: pairs[(t, cfg.views[0], cfg.seeds[0])]["demo_seeds"] for t in cfg.tasks},
        "episode_seeds": {str(s): episode_seeds(s, cfg.episodes) for s in cfg.seeds},
        "encoder_fingerprint": fp, "timings": timings, "environment": environment_info()})
    return df


def kitchen_episode_frame(method: str, episodes: dict[tuple[str, str, int], list[dict]], key: str) -> pd.DataFrame:
    rows = []
    for (task, view, seed), eps in episodes.items():
        for r in eps:
            rows.append({"task": task, "view": VIEW_LABEL[view], "method": method, "seed": int(seed),
                         "episode": int(r["episode_seed"]) - int(seed), "episode_seed": int(r["episode_seed"]),
                         "success": bool(r[key]), "success_any": bool(r["success_any"]),
                         "first_success_step": int(r["first_success_step"]),
                         "success_final": bool(r["success_final"]), "success_r3m": bool(r["success_r3m"])})
    return pd.DataFrame(rows, columns=KITCHEN_EPISODE_COLUMNS)


def as_units(episodes: pd.DataFrame) -> pd.DataFrame:
    """Episodes with ``task`` = "<task>/<view>": the 10 (task, view) units the paper averages over, as the
    strata of :mod:`spa_lite.embodied.stats` (the mean over units is the paper's benchmark mean)."""
    out = episodes.copy()
    out["task"] = out["task"].astype(str) + "/" + out["view"].astype(str)
    return out[EPISODE_COLUMNS]


# ----------------------------------------------------------------------------- several methods

def kitchen_configs(encoders, budget: str = "default", ceiling: bool = True, blind: bool = True,
                    **overrides) -> list[KitchenEvalConfig]:
    """One config per encoder (+ the blind control and the state ceiling), all with the same parameters; every
    value checked here."""
    from spa_lite.embodied.compare import check_encoders

    encoders = [encoders] if isinstance(encoders, str) else list(encoders)
    if not encoders:
        raise ValueError("encoders=[] must name at least one encoder")
    for k in ("obs_mode", "encoder", "method"):
        if k in overrides:
            raise ValueError(f"{k}= is set per method by the comparison; remove it from the options")
    cfgs = [KitchenEvalConfig.from_budget(budget, encoder=e, **overrides) for e in encoders]
    names = [c.method for c in cfgs]
    if len(set(names)) != len(names):
        raise ValueError(f"encoders={encoders!r} give duplicate method names {names}")
    check_encoders(encoders, [overrides["size"]] if overrides.get("size") else ())
    if blind:
        cfgs.append(KitchenEvalConfig.from_budget(budget, obs_mode="proprio", **overrides))
    if ceiling:
        cfgs.append(KitchenEvalConfig.from_budget(budget, obs_mode="state", **overrides))
    return cfgs


def paper_kitchen_means(paper_dir: str | Path | None = None) -> pd.DataFrame:
    """The paper's Franka Kitchen benchmark mean ± std per method, from its per-task table
    (``data/paper/appx_fk.csv``, 5 tasks × 2 views × 3 seeds) by :func:`spa_lite.paper.metrics.benchmark_means`."""
    from spa_lite.paper.metrics import benchmark_means
    from spa_lite.utils.paths import repo_path

    root = Path(paper_dir) if paper_dir is not None else repo_path("data/paper")
    return benchmark_means(pd.read_csv(root / "appx_fk.csv"))[["method", "n_tasks", "n_seeds", "mean", "std"]]


def run_kitchen_comparison(encoders, out_dir: str | Path, budget: str = "default", ceiling: bool = True,
                           blind: bool = True, demo_root: str | Path = DEMO_ROOT, progress: bool = True, n_boot: int = 2000,
                           **overrides):
    """Evaluate ``encoders`` (+ the state ceiling) on a kitchen budget into ``out_dir`` (resumable).

    Returns a :class:`spa_lite.embodied.compare.Comparison` whose episodes are in unit form (:func:`as_units`);
    ``result.json`` holds the intervals per (task, view) unit and for the mean over the 10 units, the paired
    differences, each method's gap to the ceiling, the benchmark mean ± std over (seed, view) runs as the paper
    computes it (:func:`spa_lite.paper.metrics.benchmark_means`), and the paper's own numbers beside them."""
    from spa_lite.embodied.compare import Comparison, run_methods, summarize
    from spa_lite.paper.metrics import benchmark_means, mean_rank

    cfgs = kitchen_configs(encoders, budget, ceiling, blind, **overrides)
    out = Path(out_dir)
    c0 = cfgs[0]
    n_units = len(c0.tasks) * len(c0.views)
    power = {**budget_power(episodes=c0.episodes, seeds=len(c0.seeds), tasks=n_units), "budget": c0.budget}
    if progress:
        print(power_line(power), flush=True)
    t0 = time.time()
    df, ep, walls = run_methods([(c.method, lambda d, c=c: run_kitchen(c, d, demo_root=demo_root, progress=progress))
                                 for c in cfgs], out)
    units = as_units(ep)
    pixel = [c.method for c in cfgs if c.obs_mode != "state"]  # the blind control compares like an encoder
    summary = summarize(units, df.assign(task=df["task"] + "/" + df["view"]), pixel, CEILING if ceiling else None,
                        n_boot=n_boot)
    demo_sets = {c.method: read_json(out / c.method / "result.json")["demo_seeds"] for c in cfgs}
    bm = benchmark_means(df)
    ranks = mean_rank(df[df["method"] != CEILING])  # among the encoders and the blind control, as the paper ranks
    summary.update({
        "benchmark": BENCHMARK, "suite": SUITE, "ceiling_label": CEILING_LABEL, "units": "task/view",
        "budget": {**get_kitchen_budget(budget.split("+")[0]).config(), "label": c0.budget,
                   **{k: getattr(c0, k) for k in ("demos", "episodes", "seeds", "steps", "eval_every", "score")}},
        "power": {**power, "line": power_line(power)},
        "paired_design": {"same_demo_seeds": all(d == next(iter(demo_sets.values())) for d in demo_sets.values()),
                          "same_episode_seeds": True, "episode_seeds": {str(s): episode_seeds(s, c0.episodes)
                                                                        for s in c0.seeds}},
        "benchmark_means": {r.method: {"mean": float(r.mean), "std": float(r.std), "runs": "seed x view",
                                       "mean_rank": float(ranks.get(r.method, float("nan")))}
                            for r in bm.itertuples()},
        "paper_benchmark_means": {r.method: {"mean": float(r.mean), "std": float(r.std)}
                                  for r in paper_kitchen_means().itertuples()},
        "params": {k: v for k, v in dataclasses.asdict(c0).items() if k not in ("encoder", "method")},
        "wall_s": {**walls, "total": round(time.time() - t0, 1)}, "environment": environment_info()})
    atomic_write_json(out / "result.json", summary)
    return Comparison(df, units, summary)


@dataclass
class KitchenCLIArgs(RunFlags, SizeFlags, ReadoutFlags):
    """The flags of ``python -m spa_lite.embodied.kitchen_eval``: the shared embodied flags
    (:mod:`spa_lite.embodied.cli_flags`) and Kitchen's own; each size left unset is the budget's."""

    encoders: tuple[str, ...] = ("random:tiny",)
    """encoder specs (run folder, zoo:NAME, timm:NAME, random:PRESET, control:pixels8, ...), space-separated"""
    out: str | None = None
    """output folder (unset: results/kitchen/BUDGET)"""
    views: str | None = None
    """comma-separated camera views (unset: the budget's)"""
    steps: int | None = None
    """policy training steps (unset: the budget's)"""
    eval_every: int | None = None
    """evaluate every N steps, 0 = the last only (unset: the budget's)"""
    score: Literal["last", "max"] | None = None
    """last epoch, or the running maximum over periodic evaluations (unset: the budget's)"""
    success: str | None = None
    """the success rule, one of SUCCESS_KEYS (unset: the budget's)"""
    no_ceiling: bool = False
    """leave out the privileged-state policy (the ceiling)"""
    no_blind: bool = False
    """leave out the proprio-only (blind) control"""


def main(argv: list[str] | None = None) -> int:
    """``python -m spa_lite.embodied.kitchen_eval --encoders random:tiny zoo:mae-tiny-2k --budget default``."""

    def body(a: KitchenCLIArgs) -> int:
        from spa_lite.embodied.compare import comparison_table
        from spa_lite.embodied.controls import readout_specs

        kw = given(a, ("tasks", "views", "demos", "episodes", "steps", "eval_every", "horizon", "size", "seeds",
                       "score", "success"))
        cmp = run_kitchen_comparison(readout_specs(list(a.encoders), a.readout), out_dir(a, f"results/kitchen/{a.budget}"),
                                     a.budget, ceiling=not a.no_ceiling, blind=not a.no_blind, demo_root=a.demo_root,
                                     workers=a.workers, device=a.device, **kw)
        print(comparison_table(cmp.summary).to_string())
        return 0

    return run_cli(KitchenCLIArgs, argv, "python -m spa_lite.embodied.kitchen_eval",
                   "Franka Kitchen (R3M protocol, SPA paper) on frozen encoders + the state ceiling", body)


__all__ = ["BENCHMARK", "SUITE", "VIEW_LABEL", "CEILING", "BLIND", "OBS_MODES", "KITCHEN_BUDGETS", "KitchenBudget", "get_kitchen_budget",
           "KitchenEvalConfig", "parse_kitchen_tasks", "parse_views", "kitchen_demos", "kitchen_dataset", "time_feature",
           "KitchenRolloutSpec", "run_kitchen_one", "run_kitchen", "kitchen_episode_frame", "as_units",
           "episode_seeds", "close_kitchen_cached", "kitchen_configs", "paper_kitchen_means", "run_kitchen_comparison",
           "KitchenCLIArgs", "main"]

if __name__ == "__main__":
    import sys

    sys.exit(main())
