"""One encoder, several tasks and training seeds: demos → features → BC → rollouts → results.

Layout of ``out_dir``: ``pairs/<task>__seed<seed>.json`` (one per finished (task, seed),
written atomically — a rerun with the same parameters skips them; different parameters
raise rather than mix), ``results.csv`` (long format, :mod:`spa_lite.embodied.results`),
``episodes.csv`` (one row per scored evaluation episode: task, method, seed, episode,
episode_seed, success, success_any, first_success_step — the unit of every interval) and
``result.json`` (parameters, environment, per-task means and two-level bootstrap intervals,
the demo and episode seeds, timings).

Training: the seeds of a task train in parallel over the rollout workers, each on one thread
(:func:`spa_lite.embodied.bc.train_policies`), so the weights — and every number after them — do
not depend on the number of workers.

Paired design: the demonstrations of a task are a function of the demo parameters only
(task, size, camera, horizon, demo seed, success rule; :class:`~spa_lite.embodied.demos.DemoConfig`)
and the evaluation episodes of training seed ``s`` are ``s + e``; neither depends on the
encoder, so two encoders evaluated with the same parameters see the same demos and the same
episodes (``tests/test_embodied_paired.py`` checks it, initial states included), and
:func:`spa_lite.embodied.stats.paired_success_difference` compares them episode by episode.

Scoring (``score``): VC-1 evaluates every 5 epochs and logs the running maximum; whether
papers report that maximum or the last epoch is not stated (vc1_protocol.md). Default here
``score="last"`` with ``eval_every=0`` (one evaluation after the last epoch — 20× cheaper);
``eval_every=5, score="max"`` is VC-1's logged number (the policy's weights are kept at every
evaluation epoch and rolled out after training). Every results row says which in ``note``,
and result.json in ``score_rule``. (A max over evaluations picks the luckiest of them, so its
intervals are optimistic.)
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pandas as pd

from spa_lite.embodied.bc import (BCConfig, FeatureConfig, bc_dataset, demo_embeddings, state_scale,
                                  encoder_fingerprint, policy_from)
from spa_lite.embodied.demos import DEMO_ROOT, MAX_PATH_LENGTH, DemoConfig, collect_demos, load_demos
from spa_lite.embodied.envs import CAMERAS
from spa_lite.embodied.engine import (PairStore, Prepared, episode_seeds, frozen_encoder,  # noqa: F401
                                      method_name, parse_seeds,  # (the shared helpers: re-exported here)
                                      run_units, snapshot_epochs)
from spa_lite.embodied.budgets import check_seed_spacing, get_budget, record_params, score_rule_text
from spa_lite.embodied.results import episode_frame, result_row, task_means, to_frame
from spa_lite.embodied.stats import method_intervals
from spa_lite.embodied.rollout import close_cached, policy_spec, run_episodes
from spa_lite.embodied.tasks import VC1_METAWORLD_TASKS, parse_tasks
from spa_lite.utils.device import resolve_device
from spa_lite.utils.env import environment_info
from spa_lite.utils.hashing import params_hash
from spa_lite.utils.io import atomic_write_csv, atomic_write_json
from spa_lite.utils.seed import PAPER_SEEDS
from spa_lite.utils.validate import check_choice, check_range


@dataclass
class EmbodiedConfig:
    """An embodied evaluation of one encoder (VC-1 Meta-World protocol at lite scale)."""

    encoder: str = "random:tiny"  # run folder, checkpoint file, "random:<preset>[:<seed>]" or "control:pixels8"
    method: str | None = None  # name in the results (default: from the encoder spec)
    tasks: list[str] = field(default_factory=lambda: list(VC1_METAWORLD_TASKS))  # task names ("vc1" = the five)
    demos: int = 25  # successful expert demonstrations per task (VC-1 Meta-World: 25)
    episodes: int = 25  # evaluation episodes per (task, seed) (VC-1: 25; SPA appendix: 50)
    seeds: list[int] = field(default_factory=lambda: list(PAPER_SEEDS))  # training seeds (paper: 100, 200, 300)
    epochs: int = 100  # BC epochs (VC-1: 100)
    horizon: int = 500  # steps per demo and per evaluation episode (env max 500)
    size: int | None = None  # rendered side in px (None: the encoder's img_size)
    camera: str = "top_cap2"  # camera (top_cap2 = VC-1's, placed as a free camera)
    obs_mode: Literal["pixels", "state"] = "pixels"  # "state": privileged 39-D state (sanity check)
    history: int = 3  # frame history fused flare-style (VC-1: 3)
    proprio: bool = True  # append obs[:4] to the image features (VC-1: on)
    success: Literal["final", "any"] = "final"  # success at the final step (VC-1) or at any step
    eval_every: int = 0  # evaluate every N epochs too (VC-1: 5); 0 = after the last epoch only
    score: Literal["last", "max"] = "last"  # reported value: last evaluation or running max
    batch_size: int = 256  # BC batch (VC-1: 256)
    lr: float = 1e-3  # BC Adam learning rate (VC-1: 1e-3)
    demo_seed: int = 0  # demonstration seed family
    workers: int = 2  # rollout processes (spawn)
    fast_render: bool = True  # no shadows/reflections/multisampling
    budget: str = "custom"  # label only: the named budget the evaluation sizes came from
    device: str = "cpu"  # auto | cpu | cuda: frozen encoder (demo features, rollouts) and BC training; not in a result's identity
    # obs_mode="state" only: Gaussian noise on each state dimension, this many times its spread over the demos, each
    # step of training and rollouts (how precise a state must be to act on it; issue 26). In a record's identity
    # only when non-zero, so the noiseless records keep their hashes.
    state_noise: float = 0.0
    # optional per-dimension multipliers of state_noise (one per state dimension), e.g. a decoder's own relative
    # error per dimension: noise on dimension d is state_noise x state_noise_dims[d] x its spread; in a record's
    # identity only when given
    state_noise_dims: tuple[float, ...] | None = None

    @classmethod
    def from_budget(cls, budget: str, **overrides) -> "EmbodiedConfig":
        """The config of a named budget (``smoke``, ``default``, ``paper``; see
        :mod:`spa_lite.embodied.budgets`), ``overrides`` winning (the label then says so)."""
        b = get_budget(budget)
        sized = {k for k in b.config() if k in overrides}
        label = b.name if not sized else f"{b.name}+" + ",".join(sorted(sized))
        return cls(**{**b.config(), **overrides, "budget": label})

    def __post_init__(self) -> None:
        self.tasks = parse_tasks(self.tasks)
        self.seeds = parse_seeds(self.seeds)
        check_range("demos", self.demos, 1, integer=True)
        check_range("episodes", self.episodes, 1, integer=True)
        check_range("epochs", self.epochs, 1, integer=True)
        check_range("horizon", self.horizon, 1, MAX_PATH_LENGTH, integer=True)
        if self.size is not None:
            check_range("size", self.size, 8, 1024, integer=True)
        check_choice("camera", self.camera, CAMERAS)
        check_choice("obs_mode", self.obs_mode, ("pixels", "state"))
        check_range("history", self.history, 1, integer=True)
        check_choice("success", self.success, ("final", "any"))
        check_range("eval_every", self.eval_every, 0, integer=True)
        check_choice("score", self.score, ("last", "max"))
        if self.score == "max" and self.eval_every == 0:
            raise ValueError("score='max' needs eval_every > 0 (a running max over periodic evaluations)")
        check_range("workers", self.workers, 1, 64, integer=True)
        self.device = str(resolve_device(self.device))  # validates, and "auto" becomes what it chose
        check_range("state_noise", self.state_noise, 0.0, 100.0)
        if self.state_noise > 0 and self.obs_mode != "state":
            raise ValueError(f"state_noise={self.state_noise} is noise on the privileged state; allowed: 0 with "
                             f"obs_mode={self.obs_mode!r}, or obs_mode='state'")
        if self.state_noise_dims is not None:
            self.state_noise_dims = tuple(float(x) for x in self.state_noise_dims)
            if self.state_noise == 0 or any(not (0 <= x < float("inf")) for x in self.state_noise_dims):
                raise ValueError(f"state_noise_dims={self.state_noise_dims!r} multiply state_noise per dimension; "
                                 f"allowed: finite values >= 0 with state_noise > 0")
        if self.method is None:
            shaped = "-shaped" if self.state_noise_dims is not None else ""
            self.method = (method_name(self.encoder) if self.obs_mode != "state" else
                           f"state-noise{self.state_noise:g}{shaped}" if self.state_noise > 0 else "state-oracle")
        check_seed_spacing(self.seeds, self.episodes)
        if max(self.seeds) + self.episodes > 1_000_000:
            raise ValueError(f"seeds + episodes must stay below the demo seeds (1e6); got seeds={self.seeds}")

    def pair_params(self) -> dict:
        """Parameters that define every (task, seed) result (all but tasks/seeds/workers)."""
        return record_params(self, ("tasks", "seeds", "workers", "budget", "device"),
                             unless_set={"state_noise": 0.0, "state_noise_dims": None})

    def score_rule(self) -> str:
        """Which evaluation a number is: the last epoch's, or VC-1's running maximum."""
        return score_rule_text(self.score, self.eval_every)

    def note(self) -> str:
        when = "final step" if self.success == "final" else "any step"
        return f"success at {when}; {self.score_rule()}; {self.episodes} episodes; {self.demos} demos"


def _demo_config(cfg: EmbodiedConfig, task: str, size: int, pixels: bool) -> DemoConfig:
    return DemoConfig(task=task, n_demos=cfg.demos, size=size, camera=cfg.camera, horizon=cfg.horizon,
                      seed=cfg.demo_seed, success=cfg.success, pixels=pixels, fast_render=cfg.fast_render)


def _demos_failed(dcfg: DemoConfig, root: str | Path) -> str:
    """One line for an expert that kept too few demos: names the horizon and what would help."""
    folder = Path(root) / dcfg.cache_key()
    kept = len(list(folder.glob("ep_*.npz")))
    tried = kept + len(list(folder.glob("failed_*.json")))
    longer = f"a longer horizon (at most {MAX_PATH_LENGTH}, VC-1's), " if dcfg.horizon < MAX_PATH_LENGTH else ""
    return (f"horizon={dcfg.horizon}: the {dcfg.task} expert succeeded (success={dcfg.success!r}) in only {kept} of "
            f"{tried} episodes, so demos={dcfg.n_demos} cannot be collected; allowed: {longer}"
            f"success='any', or fewer demos")


def check_demos(cfg: EmbodiedConfig, tasks, demo_root: str | Path = DEMO_ROOT, progress: bool = False) -> None:
    """Can the expert give ``cfg.demos`` demonstrations of every task at ``cfg.horizon``? Answered before any
    frame is rendered, by collecting the state-only demos (no rendering; the same episodes, so the same
    successes, and exactly the demos the state ceiling trains on, so they are reused). Raises ValueError."""
    size = (cfg.size or 64) if cfg.obs_mode == "state" else 64  # the ceiling's size: its demo cache key
    check_expert_demos([_demo_config(cfg, task, size, pixels=False) for task in tasks], demo_root, progress)


def check_expert_demos(dcfgs: list[DemoConfig], demo_root: str | Path = DEMO_ROOT, progress: bool = False) -> None:
    """Collect each (state-only) demo config; one whose expert keeps too few successful episodes raises
    ValueError saying so and what is allowed instead (:func:`_demos_failed`)."""
    for dcfg in dcfgs:
        try:
            collect_demos(dcfg, root=demo_root, progress=progress)
        except RuntimeError:
            raise ValueError(_demos_failed(dcfg, demo_root)) from None


def run_embodied(cfg: EmbodiedConfig, out_dir: str | Path, demo_root: str | Path = DEMO_ROOT,
                 progress: bool = True) -> pd.DataFrame:
    """Evaluate ``cfg`` into ``out_dir`` (resumable); returns the long-format results frame.

    The per-episode outcomes are in ``out_dir/episodes.csv`` (:func:`load_episodes`). Before anything is
    rendered or ``out_dir`` is created: the render size must suit the encoder, and the expert must reach
    ``cfg.demos`` successful demos of every task at ``cfg.horizon`` (:func:`check_demos`).
    """
    out = Path(out_dir)
    encoder, size, fp_before = frozen_encoder(cfg.encoder if cfg.obs_mode == "pixels" else None, cfg.device,
                                              cfg.size)
    store = PairStore(out, {**cfg.pair_params(), "size": size})
    check_demos(cfg, [t for t in cfg.tasks if not all(store.exists(t, s) for s in cfg.seeds)],
                demo_root, progress=progress)
    out.mkdir(parents=True, exist_ok=True)
    fc0 = FeatureConfig(obs_mode=cfg.obs_mode, history=cfg.history, proprio=cfg.proprio)
    bcc = BCConfig(epochs=cfg.epochs, batch_size=cfg.batch_size, lr=cfg.lr)
    timings: dict[str, float] = {}
    key = "success_final" if cfg.success == "final" else "success_any"

    def loaded(k, rec):
        if cfg.score == "max" and "scored_epoch" not in rec:
            raise ValueError(f"out_dir={str(out)!r}: {store.path(k[0], k[-1]).name} predates per-episode results of "
                             f"the scored evaluation (score='max'); use a new out_dir")
        return rec

    def prepare(task, _views) -> Prepared:
        dcfg = _demo_config(cfg, task, size, pixels=cfg.obs_mode == "pixels")
        try:
            demos = load_demos(dcfg, root=demo_root, progress=progress)
        except RuntimeError:  # check_demos passed, yet the rendered run kept too few
            raise ValueError(_demos_failed(dcfg, demo_root)) from None
        emb = None
        if encoder is not None:
            cache = Path(demo_root) / dcfg.cache_key() / f"features_{fp_before}.pt"
            emb = demo_embeddings(encoder, demos, cache=cache, progress=progress)
        fc = fc0
        if cfg.state_noise > 0:
            scale = state_scale(demos)
            if cfg.state_noise_dims is not None:
                if len(cfg.state_noise_dims) != len(scale):
                    raise ValueError(f"state_noise_dims has {len(cfg.state_noise_dims)} values; allowed: one "
                                     f"per state dimension ({len(scale)})")
                scale = tuple(s * m for s, m in zip(scale, cfg.state_noise_dims))
            fc = dataclasses.replace(fc, state_noise=cfg.state_noise, state_scale=scale)
        x, y = bc_dataset(fc, demos, emb)
        kw = dict(task=task, features=fc, encoder=cfg.encoder if encoder is not None else None, size=size,
                  camera=cfg.camera, horizon=cfg.horizon, fast_render=cfg.fast_render, device=cfg.device)

        def roll_out(policy_config, policy_state, eps, desc, pool):
            policy = policy_from(policy_config, policy_state)  # periodic snapshots (VC-1), then the last
            return run_episodes(policy_spec(policy, **kw), eps, pool=pool, progress=progress, desc=desc)

        def record(r, _view):
            best, curve = r["best"], r["curve"]
            return {
                "row": result_row(task, cfg.method, r["seed"], best["value"], cfg.episodes, note=cfg.note()),
                **store.stamp(task), "bc_loss": r["train"]["losses"],
                "curve": [{"epoch": c["epoch"], "success_rate": 100.0 * c["value"] / cfg.episodes} for c in curve],
                "scored_epoch": best["epoch"], "episodes": best["episodes"],
                "episodes_last_epoch": None if best is curve[-1] else curve[-1]["episodes"],
                "wall_s": r["wall_s"],
                "demo_seeds": [int(d["episode_seed"]) for d in demos], "environment": environment_info()}

        return Prepared(x, y, bcc, snapshot_epochs(cfg.epochs, cfg.eval_every), roll_out,
                        lambda res: sum(e[key] for e in res), record, task, f"bc {task}")

    pairs = run_units(store, [(t, None) for t in cfg.tasks], cfg.seeds, cfg.episodes, cfg.score, cfg.workers,
                      prepare, device=cfg.device, progress=progress, desc=f"tasks [{cfg.method}]",
                      close=close_cached, loaded=loaded, timings=timings)
    unchanged = None
    if encoder is not None:
        unchanged = encoder_fingerprint(encoder) == fp_before
        if not unchanged:
            raise RuntimeError("the encoder's weights changed during the embodied evaluation (it must stay frozen)")
    order = [(t, s) for t in cfg.tasks for s in cfg.seeds]
    df = to_frame([pairs[k]["row"] for k in order])
    eps = episode_frame(cfg.method, {k: pairs[k]["episodes"] for k in order},
                        success_key="success_final" if cfg.success == "final" else "success_any")
    atomic_write_csv(out / "results.csv", df)
    atomic_write_csv(out / "episodes.csv", eps)
    means = task_means(df)
    iv = method_intervals(eps)[cfg.method]
    atomic_write_json(out / "result.json", {
        "method": cfg.method, "obs_mode": cfg.obs_mode, "budget": cfg.budget, "score_rule": cfg.score_rule(),
        "params": {**store.params(), "tasks": cfg.tasks, "seeds": cfg.seeds, "workers": cfg.workers, "device": cfg.device},
        "per_task_mean": {r.task: {"mean": r.mean, "std": r.std, "seeds": int(r.seeds)}
                          for r in means.itertuples() if r.method == cfg.method},
        "interval": {"tasks": {t: v.as_dict() for t, v in iv["tasks"].items()}, "mean": iv["mean"].as_dict(),
                     "method": "two-level bootstrap: training seeds, then episodes within a seed; tasks "
                               "resampled separately (spa_lite.embodied.stats)"},
        "success_any_step": {t: float(100.0 * eps.loc[eps["task"] == t, "success_any"].mean()) for t in cfg.tasks},
        "demo_seeds": {t: pairs[(t, cfg.seeds[0])]["demo_seeds"] for t in cfg.tasks},
        "episode_seeds": {str(s): episode_seeds(s, cfg.episodes) for s in cfg.seeds},
        "encoder_fingerprint": fp_before, "encoder_unchanged": unchanged, "timings": timings,
        "environment": environment_info()})
    return df


def load_episodes(out_dir: str | Path) -> pd.DataFrame:
    """The per-episode results (``episodes.csv``) of a :func:`run_embodied` output folder."""
    p = Path(out_dir) / "episodes.csv"
    if not p.is_file():
        raise ValueError(f"out_dir={str(out_dir)!r} has no episodes.csv; run spa_lite.embodied.run_embodied "
                         f"there first")
    return pd.read_csv(p)


__all__ = ["EmbodiedConfig", "run_embodied", "frozen_encoder", "params_hash", "check_demos", "check_expert_demos", "parse_seeds", "method_name", "episode_seeds",
           "load_episodes", "PAPER_SEEDS"]
