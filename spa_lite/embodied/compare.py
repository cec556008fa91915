"""Several encoders on one budget, side by side with the state-policy ceiling, with intervals.

:func:`run_comparison` evaluates every encoder with the same parameters (hence the same
demonstrations and the same episode seeds — the paired design of
:mod:`spa_lite.embodied.runner`) and, unless ``ceiling=False``, the privileged-state policy
(``obs_mode="state"``: the 39-D simulator state instead of pixels, same demos, seeds and
episodes). The state policy is the ceiling of what behaviour cloning reaches here; a pixel
encoder's number reads against it, and a task whose ceiling is low says more about BC than
about the encoder.

Layout of ``out_dir``: one :func:`~spa_lite.embodied.runner.run_embodied` folder per method
(``<method>/``, resumable) and, over all of them, ``results.csv`` (long format), ``episodes.csv``
(per episode) and ``result.json``: the budget and its power statement, the scoring rule, per
method and task the success rate with its two-level bootstrap interval
(:mod:`spa_lite.embodied.stats`), every pair of pixel methods' paired difference with its verdict
and the difference these runs could resolve, each method's gap to the ceiling, and a check that
all methods saw the same demos and episodes.
"""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import pandas as pd

from spa_lite.embodied.budgets import budget_power, get_budget, power_line
from spa_lite.embodied.demos import DEMO_ROOT
from spa_lite.embodied.results import score_rule
from spa_lite.embodied.runner import EmbodiedConfig, load_episodes, run_embodied
from spa_lite.embodied.stats import compare_methods, method_intervals, paired_success_difference
from spa_lite.stats import verdict
from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_csv, atomic_write_json, read_json

CEILING = "state-oracle"  # the method name of the privileged-state policy
CEILING_LABEL = "state ceiling (privileged 39-D state)"


@dataclasses.dataclass
class Comparison:
    """What :func:`run_comparison` returns (and writes)."""

    results: pd.DataFrame  # long format, every method incl. the ceiling
    episodes: pd.DataFrame  # one row per scored evaluation episode
    summary: dict  # the content of result.json


def comparison_configs(encoders, budget: str = "default", ceiling: bool = True, **overrides) -> list[EmbodiedConfig]:
    """One validated :class:`EmbodiedConfig` per encoder (+ the state ceiling), from a named
    budget with ``overrides`` (tasks, size, workers, score, eval_every, ...) winning."""
    if isinstance(encoders, str) or not isinstance(encoders, (list, tuple)) or not encoders:
        raise ValueError(f"encoders={encoders!r} must be a non-empty list of encoder specs")
    if not isinstance(ceiling, bool):
        raise ValueError(f"ceiling={ceiling!r} must be a bool (True or False)")
    for bad in ("encoder", "obs_mode", "method"):
        if bad in overrides:
            raise ValueError(f"{bad}={overrides[bad]!r} is set per method by run_comparison; leave it out")
    cfgs = [EmbodiedConfig.from_budget(budget, encoder=str(e), **overrides) for e in encoders]
    if ceiling:
        kw = {k: v for k, v in overrides.items() if k not in ("size",)}
        cfgs.append(EmbodiedConfig.from_budget(budget, obs_mode="state", method=CEILING, **kw))
    names = [c.method for c in cfgs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"encoders={list(encoders)!r} give the method names {names}; {dup} repeat — "
                         f"rename the run folders so every method has its own name")
    size = overrides.get("size")  # None: each encoder's own img_size, which it takes
    check_encoders((c.encoder for c in cfgs if c.obs_mode == "pixels"), sizes=() if size is None else (size,))
    return cfgs


def check_encoders(specs, sizes=()) -> None:
    """Load every encoder spec once (and check it takes each of ``sizes``, i.e. that each is a
    multiple of its patch size), so a bad one fails before any evaluation starts."""
    from spa_lite.embodied.bc import check_image_size
    from spa_lite.embodied.controls import load_feature_encoder

    for s in dict.fromkeys(specs):
        enc = load_feature_encoder(s)
        for size in sizes:
            try:
                check_image_size(enc, size)
            except ValueError as e:
                p = enc.config.patch_size
                raise ValueError(f"{e} (encoder={s!r}); allowed: a multiple of {p}, e.g. {max(p, size // p * p)} "
                                 f"or {size // p * p + p}") from None


def _pairing_check(out: Path, cfgs: list[EmbodiedConfig]) -> dict:
    """Did every method see the same demos and the same episode seeds?"""
    res = {c.method: read_json(out / c.method / "result.json") for c in cfgs}
    first = next(iter(res.values()))
    demos = all(r["demo_seeds"] == first["demo_seeds"] for r in res.values())
    episodes = all(r["episode_seeds"] == first["episode_seeds"] for r in res.values())
    return {"same_demo_seeds": demos, "same_episode_seeds": episodes,
            "demo_seeds": first["demo_seeds"], "episode_seeds": first["episode_seeds"]}


def run_methods(runs, out: Path) -> tuple[pd.DataFrame, pd.DataFrame, dict[str, float]]:
    """Evaluate each ``(method, run)`` of ``runs`` in turn: ``run(out / method)`` writes that method's resumable
    folder (with its ``episodes.csv``) and returns its long-format results. Returns every method's results and
    episodes (also written to ``out/results.csv`` and ``out/episodes.csv``) and each method's wall seconds."""
    frames, eps, walls = [], [], {}
    for method, run in runs:
        t1 = time.time()
        frames.append(run(out / method))
        eps.append(load_episodes(out / method))
        walls[method] = round(time.time() - t1, 1)
    df = pd.concat(frames, ignore_index=True)
    ep = pd.concat(eps, ignore_index=True)
    atomic_write_csv(out / "results.csv", df)
    atomic_write_csv(out / "episodes.csv", ep)
    return df, ep, walls


def run_comparison(encoders, out_dir: str | Path, budget: str = "default", ceiling: bool = True,
                   demo_root: str | Path = DEMO_ROOT, progress: bool = True, n_boot: int = 2000,
                   **overrides) -> Comparison:
    """Evaluate ``encoders`` (+ the state ceiling) on ``budget`` into ``out_dir`` (resumable)."""
    from spa_lite.utils.validate import check_out_dir, check_range

    check_range("n_boot", n_boot, 1, integer=True)  # before the first rollout, not after the last
    check_out_dir("out", out_dir)
    cfgs = comparison_configs(encoders, budget, ceiling, **overrides)
    b = get_budget(budget)
    out = Path(out_dir)
    tasks = cfgs[0].tasks
    n_ep, n_seeds = cfgs[0].episodes, len(cfgs[0].seeds)
    power = {**budget_power(episodes=n_ep, seeds=n_seeds, tasks=len(tasks)), "budget": cfgs[0].budget}
    if progress:
        print(power_line(power), flush=True)
    t0 = time.time()
    df, ep, walls = run_methods([(c.method, lambda d, c=c: run_embodied(c, d, demo_root=demo_root, progress=progress))
                                 for c in cfgs], out)
    summary = summarize(ep, df, [c.method for c in cfgs if c.obs_mode == "pixels"],
                        CEILING if ceiling else None, n_boot=n_boot)
    # the same statement at the rates the first pixel method measured (sharper than p = 0.5)
    ref = summary["pixel_methods"][0] if summary["pixel_methods"] else None
    observed = None
    if ref is not None:
        rates = [summary["methods"][ref]["tasks"][t]["estimate"] / 100.0 for t in tasks]
        observed = {**budget_power(episodes=n_ep, seeds=n_seeds, tasks=len(tasks), rates=rates),
                    "budget": cfgs[0].budget, "rates_from": ref}
        observed["line"] = power_line(observed)
    summary.update({
        "budget": {**b.as_dict(), "label": cfgs[0].budget, **{k: getattr(cfgs[0], k) for k in b.config()},
                   "trials": n_ep * n_seeds},
        "power": {**power, "line": power_line(power)},
        "power_at_observed_rates": observed,
        "paired_design": _pairing_check(out, cfgs),
        "params": {k: v for k, v in dataclasses.asdict(cfgs[0]).items() if k not in ("encoder", "method")},
        "wall_s": {**walls, "total": round(time.time() - t0, 1)}, "environment": environment_info()})
    atomic_write_json(out / "result.json", summary)
    return Comparison(df, ep, summary)


def summarize(episodes: pd.DataFrame, results: pd.DataFrame, pixel_methods: list[str], ceiling: str | None,
              n_boot: int = 2000) -> dict:
    """Intervals per method and task, paired differences of the pixel methods, gaps to the ceiling."""
    iv = method_intervals(episodes, n_boot=n_boot)
    methods = {m: {"tasks": {t: v.as_dict() for t, v in d["tasks"].items()}, "mean": d["mean"].as_dict(),
                   "seeds": d["seeds"], "episodes_per_seed": d["episodes_per_seed"],
                   "score": score_rule(results[results["method"] == m]),
                   "kind": "ceiling" if m == ceiling else "pixels"}
               for m, d in iv.items()}
    out = {"methods": methods, "pixel_methods": list(pixel_methods), "ceiling": ceiling,
           "score_rule": score_rule(results),
           "interval_method": "95 % percentile interval of a two-level bootstrap (training seeds, then episodes "
                              "within a seed; tasks resampled separately; mean over tasks)",
           "differences": compare_methods(episodes, pixel_methods, n_boot=n_boot) if len(pixel_methods) > 1 else []}
    if ceiling is not None:
        gaps = {}
        for m in pixel_methods:
            d = paired_success_difference(episodes, ceiling, m, n_boot=n_boot)
            gaps[m] = {"difference": d.as_dict(), "verdict": verdict(d, ceiling, m, lower_is_better=False)}
        out["gap_to_ceiling"] = gaps
    return out


def _cell(iv: dict, decimals: int) -> str:
    return f"{iv['estimate']:.{decimals}f} [{iv['lo']:.{decimals}f}, {iv['hi']:.{decimals}f}]"


def comparison_table(summary: dict, decimals: int = 1) -> pd.DataFrame:
    """Methods × tasks of "rate [lo, hi]" (%, 95 % two-level bootstrap), the mean over tasks, the
    evaluation size and the scoring rule; the state ceiling is the last row."""
    rows = {}
    order = list(summary["pixel_methods"]) + ([summary["ceiling"]] if summary.get("ceiling") else [])
    for m in order:
        d = summary["methods"][m]
        label = summary.get("ceiling_label", CEILING_LABEL) if m == summary.get("ceiling") else m
        row = {t: _cell(v, decimals) for t, v in d["tasks"].items()}
        row["mean"] = _cell(d["mean"], decimals)
        eps = d["episodes_per_seed"]
        row["seeds x episodes"] = f"{len(d['seeds'])} x {eps}"
        row["score"] = d["score"]
        rows[label] = row
    return pd.DataFrame.from_dict(rows, orient="index")


def difference_table(summary: dict, decimals: int = 1) -> pd.DataFrame:
    """Every pair of pixel methods: paired difference of the mean success rate (points) with its
    interval, the verdict, and the smallest difference these runs could resolve."""
    rows = [{"a": d["a"], "b": d["b"], "a - b (points)": _cell(d["difference"], decimals),
             "resolvable at power 0.8 (points)": round(d["resolvable_difference"], decimals),
             "verdict": d["verdict"],
             "p (Holm)": "-" if d.get("p_holm") is None else f"{d['p_holm']:.3g}"} for d in summary["differences"]]
    return pd.DataFrame(rows, columns=["a", "b", "a - b (points)", "resolvable at power 0.8 (points)", "verdict",
                                       "p (Holm)"])


def load_comparison(out_dir: str | Path) -> Comparison:
    """A finished :func:`run_comparison` folder."""
    out = Path(out_dir)
    if not (out / "result.json").is_file():
        raise ValueError(f"out_dir={str(out)!r} holds no comparison result.json")
    return Comparison(pd.read_csv(out / "results.csv"), pd.read_csv(out / "episodes.csv"),
                      read_json(out / "result.json"))


__all__ = ["CEILING", "CEILING_LABEL", "Comparison", "comparison_configs", "check_encoders", "run_methods",
           "run_comparison",
           "summarize",
           "comparison_table", "difference_table", "load_comparison"]
