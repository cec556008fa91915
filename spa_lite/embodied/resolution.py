"""Success against image size: is 64 px enough to see Meta-World's objects?

At 64 px from ``top_cap2`` the button, the hammer head or the bin-picking cube are a few pixels
wide. :func:`run_resolution` evaluates each encoder at each render size on the same demos (the
same expert episodes, rendered at that size) and the same evaluation episodes, so sizes are
compared *paired*, episode by episode. The tiny ViT has fixed sin-cos position embeddings
(MAE's), so any multiple of its patch size is a valid input: at 128 px a 64-px-trained encoder
sees a 16×16 grid of 8-px patches — positions it never saw in training and patches covering a
quarter of the area — which is part of what is measured (a random-init encoder has no training
resolution, the control for that).

Decision rule (:func:`choose_size`, stated with the result): the default is the smallest size
that no larger size beats by a resolved paired difference, pooled over encoders and tasks
(strata = encoder × task). With nothing resolved the cheapest size stays.

CLI::

    python -m spa_lite.embodied.resolution --encoder random:tiny --encoder RUN --sizes 64,96,112,128 \\
        --tasks button-press-topdown,hammer --budget default --episodes 10 --seeds 100,200,300 --out OUT
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import tyro

from spa_lite.embodied.budgets import budget_power, power_line
from spa_lite.embodied.demos import DEMO_ROOT
from spa_lite.embodied.runner import EmbodiedConfig, load_episodes, method_name, run_embodied
from spa_lite.embodied.stats import hierarchical_bootstrap, paired_episodes, success_interval
from spa_lite.stats import verdict
from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_csv, atomic_write_json

DEFAULT_SIZES = (64, 96, 112, 128)
DEFAULT_TASKS = ("button-press-topdown", "hammer")


def _sizes(sizes) -> list[int]:
    if isinstance(sizes, str):
        try:
            sizes = [int(s) for s in sizes.split(",") if s.strip()]
        except ValueError:
            raise ValueError(f"sizes={sizes!r} must be comma-separated integers, e.g. '64,96,112,128'") from None
    if not isinstance(sizes, (list, tuple)) or len(sizes) < 2 or len(set(sizes)) != len(sizes) or \
            not all(isinstance(s, int) and not isinstance(s, bool) and 8 <= s <= 1024 for s in sizes):
        raise ValueError(f"sizes={sizes!r} must be two or more distinct integers in [8, 1024] (render sides in px)")
    return sorted(sizes)


def resolution_configs(encoders, sizes=DEFAULT_SIZES, budget: str = "default", tasks=DEFAULT_TASKS,
                       **overrides) -> list[tuple[str, int, EmbodiedConfig]]:
    """(encoder name, size, config) for every point, all validated before any work."""
    if isinstance(encoders, str) or not isinstance(encoders, (list, tuple)) or not encoders:
        raise ValueError(f"encoders={encoders!r} must be a non-empty list of encoder specs")
    for bad in ("size", "method", "obs_mode", "encoder"):
        if bad in overrides:
            raise ValueError(f"{bad}={overrides[bad]!r} is set per point by run_resolution; leave it out")
    out = []
    for e in encoders:
        name = method_name(str(e))
        for s in _sizes(sizes):
            out.append((name, s, EmbodiedConfig.from_budget(budget, encoder=str(e), size=s, tasks=tasks,
                                                            method=f"{name}@{s}px", **overrides)))
    names = [n for n, _, _ in out]
    if len(set(names)) != len(names) // len(_sizes(sizes)):
        raise ValueError(f"encoders={list(encoders)!r} give repeated method names {sorted(set(names))}")
    from spa_lite.embodied.compare import check_encoders

    check_encoders([str(e) for e in encoders], sizes=_sizes(sizes))  # every size must suit every patch size
    return out


def size_difference(episodes: pd.DataFrame, larger: int, smaller: int, encoders: list[str] | None = None,
                    n_boot: int = 2000, seed: int = 0):
    """Paired success(larger) − success(smaller) in points, pooled over encoders and tasks
    (strata = encoder × task, clusters = training seeds)."""
    encoders = encoders or list(dict.fromkeys(episodes["encoder"]))
    parts = []
    for e in encoders:
        sub = episodes[episodes["encoder"] == e]
        p = paired_episodes(sub, f"{e}@{larger}px", f"{e}@{smaller}px")
        parts.append(pd.DataFrame({"stratum": e + "|" + p["task"], "cluster": e + "|" + p["seed"].astype(str),
                                   "d": p[f"{e}@{larger}px"] - p[f"{e}@{smaller}px"]}))
    d = pd.concat(parts, ignore_index=True)
    return hierarchical_bootstrap(d["d"].to_numpy(), d["stratum"].to_numpy(), d["cluster"].to_numpy(),
                                  n_boot=n_boot, seed=seed)


def choose_size(episodes: pd.DataFrame, sizes: list[int], n_boot: int = 2000) -> dict:
    """The smallest size that no larger size beats by a resolved pooled paired difference."""
    sizes = sorted(sizes)
    checks = []
    for s in sizes:
        beaten = []
        for t in sizes:
            if t <= s:
                continue
            d = size_difference(episodes, t, s, n_boot=n_boot)
            checks.append({"larger": t, "smaller": s, "difference": d.as_dict(),
                           "verdict": verdict(d, f"{t}px", f"{s}px", lower_is_better=False)})
            if d.lo > 0:
                beaten.append(t)
        if not beaten:
            return {"size": s, "rule": "smallest size that no larger size beats by a resolved paired difference "
                                       "(pooled over encoders and tasks, 95 % two-level bootstrap)",
                    "checks": checks}
    raise AssertionError("unreachable: the largest size is never beaten by a larger one")


def run_resolution(encoders, out_dir: str | Path, sizes=DEFAULT_SIZES, tasks=DEFAULT_TASKS, budget: str = "default",
                   demo_root: str | Path = DEMO_ROOT, progress: bool = True, n_boot: int = 2000,
                   **overrides) -> dict:
    """Evaluate every (encoder, size) into ``out_dir/<encoder>@<size>px/`` (resumable); write
    ``episodes.csv`` (with ``encoder`` and ``size`` columns) and ``result.json``; return the summary."""
    from spa_lite.utils.validate import check_out_dir, check_range

    check_range("n_boot", n_boot, 1, integer=True)  # before the first rollout, not after the last
    check_out_dir("out", out_dir)
    plans = resolution_configs(encoders, sizes, budget, tasks, **overrides)
    out = Path(out_dir)
    c0 = plans[0][2]
    power = budget_power(episodes=c0.episodes, seeds=len(c0.seeds), tasks=len(c0.tasks))
    if progress:
        print(power_line({**power, "budget": c0.budget}), flush=True)
    frames, walls = [], {}
    t0 = time.time()
    for name, s, cfg in plans:
        t1 = time.time()
        run_embodied(cfg, out / cfg.method, demo_root=demo_root, progress=progress)
        frames.append(load_episodes(out / cfg.method).assign(encoder=name, size=s))
        walls[cfg.method] = round(time.time() - t1, 1)
    eps = pd.concat(frames, ignore_index=True)
    atomic_write_csv(out / "episodes.csv", eps)
    sizes = sorted({s for _, s, _ in plans})
    names = list(dict.fromkeys(n for n, _, _ in plans))
    curves, per_task, vs_ref = {}, {}, {}
    for n in names:
        curves[n], per_task[n], vs_ref[n] = {}, {}, {}
        for s in sizes:
            m = f"{n}@{s}px"
            curves[n][str(s)] = success_interval(eps, method=m, n_boot=n_boot).as_dict()
            per_task[n][str(s)] = {t: success_interval(eps, method=m, task=t, n_boot=n_boot).as_dict()
                                   for t in c0.tasks}
    ref = sizes[0]
    for n in names:
        for s in sizes[1:]:
            d = size_difference(eps, s, ref, encoders=[n], n_boot=n_boot)
            vs_ref[n][str(s)] = {"difference": d.as_dict(), "verdict": verdict(d, f"{n}@{s}px", f"{n}@{ref}px",
                                                                                lower_is_better=False)}
    pooled = {str(s): size_difference(eps, s, ref, n_boot=n_boot).as_dict() for s in sizes[1:]}
    choice = choose_size(eps, sizes, n_boot=n_boot)
    summary = {"encoders": names, "sizes": sizes, "tasks": c0.tasks, "budget": c0.budget,
               "episodes": c0.episodes, "seeds": c0.seeds, "trials": c0.episodes * len(c0.seeds),
               "demos": c0.demos, "horizon": c0.horizon, "epochs": c0.epochs, "score_rule": c0.score_rule(),
               "curves": curves, "per_task": per_task, "vs_smallest": vs_ref, "pooled_vs_smallest": pooled,
               "choice": choice, "power": {**power, "line": power_line({**power, "budget": c0.budget})},
               "interval_method": "95 % two-level bootstrap (seeds, then episodes); differences paired by episode",
               "wall_s": {**walls, "total": round(time.time() - t0, 1)}, "environment": environment_info()}
    atomic_write_json(out / "result.json", summary)
    return summary


def resolution_table(summary: dict, decimals: int = 1) -> pd.DataFrame:
    """Encoders × sizes: mean success over the tasks "rate [lo, hi]" and, below, the paired
    difference to the smallest size."""
    rows = {}
    ref = summary["sizes"][0]
    for n in summary["encoders"]:
        rows[n] = {f"{s}px": "{estimate:.{d}f} [{lo:.{d}f}, {hi:.{d}f}]".format(
            d=decimals, **summary["curves"][n][str(s)]) for s in summary["sizes"]}
        rows[f"{n}: minus {ref}px"] = {f"{ref}px": "—", **{
            f"{s}px": "{estimate:+.{d}f} [{lo:+.{d}f}, {hi:+.{d}f}]".format(d=decimals, **v["difference"])
            for s, v in ((int(k), v) for k, v in summary["vs_smallest"][n].items())}}
    rows[f"pooled: minus {ref}px"] = {f"{ref}px": "—", **{
        f"{s}px": "{estimate:+.{d}f} [{lo:+.{d}f}, {hi:+.{d}f}]".format(d=decimals, **v)
        for s, v in ((int(k), v) for k, v in summary["pooled_vs_smallest"].items())}}
    tab = pd.DataFrame.from_dict(rows, orient="index")[[f"{s}px" for s in summary["sizes"]]]
    tab["score"] = summary["score_rule"]
    return tab


@dataclass
class ResolutionArgs:
    """Meta-World BC success against the render side, per encoder (which image size the evaluations use)."""

    out: str
    """output folder"""
    encoder: tuple[str, ...] = ()
    """encoder spec; repeat (none: random:tiny)"""
    sizes: str = ",".join(map(str, DEFAULT_SIZES))
    """render sides in px, comma-separated"""
    tasks: str = ",".join(DEFAULT_TASKS)
    """Meta-World tasks, comma-separated"""
    budget: str = "default"
    """named budget for demos / episodes / seeds / epochs / horizon"""
    demos: int | None = None
    """demos per task (unset: the budget's)"""
    episodes: int | None = None
    """episodes per (task, seed) (unset: the budget's)"""
    epochs: int | None = None
    """BC epochs (unset: the budget's)"""
    horizon: int | None = None
    """steps per episode (unset: the budget's)"""
    seeds: str | None = None
    """training seeds, comma-separated (unset: the budget's)"""
    workers: int = 2
    """rollout processes"""
    n_boot: int = 2000
    """bootstrap resamples"""
    demo_root: str = "data/demos"
    """demonstration cache"""
    fig: str | None = None
    """also save the figure here (PNG + PDF)"""


def main(argv: list[str] | None = None) -> int:
    from spa_lite.utils.tyro_cli import parse_cli

    os.environ.setdefault("MUJOCO_GL", "egl")
    a, code = parse_cli(ResolutionArgs, argv, prog="python -m spa_lite.embodied.resolution", description=__doc__,
                        config=(tyro.conf.UseAppendAction,))
    if a is None:
        return code
    sized = {k: getattr(a, k) for k in ("demos", "episodes", "seeds", "epochs", "horizon") if getattr(a, k) is not None}
    try:
        summary = run_resolution(list(a.encoder) or ["random:tiny"], a.out, sizes=a.sizes, tasks=a.tasks, budget=a.budget,
                                 demo_root=a.demo_root, n_boot=a.n_boot, workers=a.workers, **sized)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(resolution_table(summary).to_string())
    print(f"chosen size: {summary['choice']['size']} px ({summary['choice']['rule']})")
    if a.fig:
        from spa_lite.embodied.plots import resolution_chart
        from spa_lite.plots import save_figure

        save_figure(resolution_chart(summary), a.fig)
    return 0


__all__ = ["DEFAULT_SIZES", "DEFAULT_TASKS", "resolution_configs", "size_difference", "choose_size",
           "run_resolution", "resolution_table", "main"]


if __name__ == "__main__":
    sys.exit(main())
