"""Intervals for embodied success rates: a two-level (seeds → episodes) bootstrap, stratified by task.

An embodied evaluation has two sources of chance: the training seed (BC initialisation and
batch order give a different policy) and the episode (object and goal positions drawn from
the episode seed). A per-(task, seed) success rate mixes both, and its spread over 3 seeds
says little. Here the unit is the **episode** (one row of ``episodes.csv``: task, method,
seed, episode, episode_seed, success), and an interval resamples both levels:

1. within each task (the strata, resampled independently), draw the training seeds with
   replacement;
2. within each drawn seed, draw its episodes with replacement;
3. the statistic is the mean over tasks of each task's success rate (the paper's mean
   success rate over tasks), in percent.

This is the hierarchical ("two-stage") bootstrap (Davison & Hinkley 1997, Sec. 3.8); it
carries the seed-to-seed variance that a pooled binomial ignores. ``resample="episodes"``
(seeds fixed) and ``resample="seeds"`` (episodes fixed) are there for comparison.

Paired differences: two methods evaluated on the **same** (task, seed, episode seed) units —
which :func:`spa_lite.embodied.runner.run_embodied` guarantees for any two encoders under one
set of parameters (same demos, same episode seeds) — are compared by bootstrapping the
per-episode difference ``success_a − success_b`` with the same two-level scheme;
:func:`spa_lite.stats.verdict` turns the interval into words. Levels and quantiles follow
:mod:`spa_lite.stats` (percentile intervals, ``numpy.random.default_rng(seed)``).
"""
from __future__ import annotations

from typing import Literal

import numpy as np
import pandas as pd

from spa_lite.stats import Interval, add_holm, bootstrap_p_value, verdict, z_quantile
from spa_lite.utils.validate import check_choice, check_range

EPISODE_COLUMNS = ["task", "method", "seed", "episode", "episode_seed", "success", "success_any",
                   "first_success_step"]
UNIT = ["task", "seed", "episode_seed"]  # what makes two methods' episodes the same episode
Resample = Literal["seeds_episodes", "episodes", "seeds"]
RESAMPLE = ("seeds_episodes", "episodes", "seeds")


def _codes(labels, n: int, name: str) -> np.ndarray:
    arr = np.asarray(labels)
    if arr.shape != (n,):
        raise ValueError(f"{name} has shape {arr.shape}; it must give one label per value ({n},)")
    return np.unique(arr, return_inverse=True)[1].reshape(n)


def hierarchical_replicates(values, strata, clusters, n_boot: int = 2000, seed: int = 0,
                            resample: Resample = "seeds_episodes") -> tuple[float, np.ndarray, dict]:
    """Observed statistic, bootstrap replicates [n_boot] and counts of a two-level bootstrap.

    ``values`` [N] (one per episode), ``strata`` [N] (task), ``clusters`` [N] (training seed,
    nested in the stratum). The statistic is the mean over strata of each stratum's mean value.
    """
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 1 or v.size == 0:
        raise ValueError(f"values must be a non-empty 1-D array, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("values hold NaN or inf; every episode needs a finite outcome")
    check_range("n_boot", n_boot, 1, integer=True)
    check_choice("resample", resample, RESAMPLE)
    s, c = _codes(strata, v.size, "strata"), _codes(clusters, v.size, "clusters")
    rng = np.random.default_rng(seed)
    n_strata = int(s.max()) + 1
    est, reps, n_clusters = 0.0, np.zeros(n_boot), 0
    for k in range(n_strata):
        rows = s == k
        groups = [v[rows & (c == j)] for j in np.unique(c[rows])]  # one array of episodes per seed
        m = len(groups)
        n_clusters += m
        est += np.concatenate(groups).mean()
        if resample == "episodes":
            pick = np.tile(np.arange(m), (n_boot, 1))  # [B, m] every seed, once
        else:
            pick = rng.integers(0, m, size=(n_boot, m))  # [B, m] seeds drawn with replacement
        sums = np.zeros(n_boot)
        counts = np.zeros(n_boot)
        for j, g in enumerate(groups):
            drawn = pick == j  # [B, m]: where seed j was drawn
            times = drawn.sum(axis=1)  # [B]
            if resample == "seeds":
                sums += times * g.sum()
            else:  # a fresh resample of seed j's episodes for every time it was drawn
                total = int(times.sum())
                if total:
                    idx = rng.integers(0, g.size, size=(total, g.size))
                    draw_sums = g[idx].sum(axis=1)  # [total]
                    owner = np.repeat(np.arange(n_boot), times)  # which replicate each draw belongs to
                    sums += np.bincount(owner, weights=draw_sums, minlength=n_boot)
            counts += times * g.size
        reps += sums / counts
    info = {"strata": n_strata, "clusters": n_clusters, "units": int(v.size), "resample": resample}
    return est / n_strata, reps / n_strata, info


def hierarchical_bootstrap(values, strata, clusters, n_boot: int = 2000, level: float = 0.95, seed: int = 0,
                           resample: Resample = "seeds_episodes") -> Interval:
    """Mean of strata means with a percentile interval from :func:`hierarchical_replicates`.

    ``Interval.n_units`` is the number of episodes.
    """
    check_range("level", level, 0.0, 1.0, lo_inclusive=False, hi_inclusive=False)
    est, reps, info = hierarchical_replicates(values, strata, clusters, n_boot, seed, resample)
    a = (1.0 - level) / 2.0
    lo, hi = np.quantile(reps, [a, 1.0 - a])
    return Interval(float(est), float(lo), float(hi), level, info["units"], n_boot, bootstrap_p_value(reps))


def check_episodes(episodes: pd.DataFrame) -> pd.DataFrame:
    """Refuse a frame that is not per-episode results (columns :data:`EPISODE_COLUMNS`, unique units)."""
    if not isinstance(episodes, pd.DataFrame):
        raise ValueError(f"episodes must be a pandas DataFrame with columns {EPISODE_COLUMNS}, "
                         f"got {type(episodes).__name__}")
    missing = [c for c in ("task", "method", "seed", "episode_seed", "success") if c not in episodes.columns]
    if missing:
        raise ValueError(f"episodes lacks columns {missing}; needs {EPISODE_COLUMNS}")
    if episodes.empty:
        raise ValueError("episodes is empty: no evaluation episodes to bootstrap")
    dup = episodes.duplicated(["method"] + UNIT)
    if dup.any():
        raise ValueError(f"episodes has {int(dup.sum())} repeated (method, task, seed, episode_seed) rows, e.g. "
                         f"{episodes.loc[dup, ['method'] + UNIT].iloc[0].to_dict()}")
    return episodes


def _percent(episodes: pd.DataFrame, value: str) -> np.ndarray:
    if value not in episodes.columns:
        raise ValueError(f"value={value!r} is not a column of episodes; choose 'success' or 'success_any'")
    return 100.0 * episodes[value].astype(float).to_numpy()


def success_interval(episodes: pd.DataFrame, method: str | None = None, task: str | None = None,
                     value: str = "success", n_boot: int = 2000, level: float = 0.95, seed: int = 0,
                     resample: Resample = "seeds_episodes") -> Interval:
    """Success rate (%) of one method — one task, or the mean over its tasks — with its interval."""
    df = check_episodes(episodes)
    if method is not None:
        if method not in set(df["method"]):
            raise ValueError(f"method={method!r} is not in the episodes; present: {sorted(set(df['method']))}")
        df = df[df["method"] == method]
    elif df["method"].nunique() > 1:
        raise ValueError(f"method=None but the episodes hold {sorted(set(df['method']))}; name one")
    if task is not None:
        if task not in set(df["task"]):
            raise ValueError(f"task={task!r} is not in the episodes; present: {sorted(set(df['task']))}")
        df = df[df["task"] == task]
    return hierarchical_bootstrap(_percent(df, value), df["task"].to_numpy(), df["seed"].to_numpy(),
                                  n_boot, level, seed, resample)


def method_intervals(episodes: pd.DataFrame, value: str = "success", n_boot: int = 2000, level: float = 0.95,
                     seed: int = 0) -> dict[str, dict]:
    """``{method: {"tasks": {task: Interval}, "mean": Interval, "seeds": [...], "episodes_per_seed": n}}``."""
    df = check_episodes(episodes)
    out: dict[str, dict] = {}
    for m, sub in df.groupby("method", sort=False):
        per = sub.groupby(["task", "seed"]).size()
        out[str(m)] = {
            "tasks": {str(t): success_interval(sub, task=t, value=value, n_boot=n_boot, level=level, seed=seed)
                      for t in dict.fromkeys(sub["task"])},
            "mean": success_interval(sub, value=value, n_boot=n_boot, level=level, seed=seed),
            "seeds": sorted(int(s) for s in set(sub["seed"])),
            "episodes_per_seed": int(per.min()) if per.min() == per.max() else [int(per.min()), int(per.max())],
        }
    return out


def paired_episodes(episodes: pd.DataFrame, a: str, b: str, value: str = "success") -> pd.DataFrame:
    """Aligned outcomes (%) of methods ``a`` and ``b`` on the same units: columns task, seed,
    episode_seed, ``a``, ``b``. Raises if the two were not evaluated on the same episodes."""
    df = check_episodes(episodes)
    for name, m in (("a", a), ("b", b)):
        if m not in set(df["method"]):
            raise ValueError(f"{name}={m!r} is not in the episodes; present: {sorted(set(df['method']))}")
    if a == b:
        raise ValueError(f"a={a!r} and b={b!r} are the same method; a paired difference needs two")
    sides = []
    for m in (a, b):
        sub = df[df["method"] == m]
        sides.append(pd.Series(_percent(sub, value), index=pd.MultiIndex.from_frame(sub[UNIT]), name=m))
    ia, ib = sides[0].index, sides[1].index
    if not ia.sort_values().equals(ib.sort_values()):
        only_a, only_b = ia.difference(ib), ib.difference(ia)
        raise ValueError(f"methods {a!r} and {b!r} were not evaluated on the same episodes "
                         f"({len(only_a)} (task, seed, episode_seed) units only in {a!r}, e.g. "
                         f"{list(only_a[:2])}; {len(only_b)} only in {b!r}, e.g. {list(only_b[:2])}): "
                         f"a paired comparison needs the same tasks, seeds and episodes")
    out = pd.concat(sides, axis=1).reset_index()
    return out.sort_values(UNIT, kind="stable").reset_index(drop=True)


def paired_success_difference(episodes: pd.DataFrame, a: str, b: str, value: str = "success",
                              n_boot: int = 2000, level: float = 0.95, seed: int = 0,
                              resample: Resample = "seeds_episodes") -> Interval:
    """Mean over tasks of success(a) − success(b), in points, with a paired two-level interval."""
    p = paired_episodes(episodes, a, b, value)
    return hierarchical_bootstrap((p[a] - p[b]).to_numpy(), p["task"].to_numpy(), p["seed"].to_numpy(),
                                  n_boot, level, seed, resample)


def resolvable_difference(episodes: pd.DataFrame, a: str, b: str, value: str = "success", alpha: float = 0.05,
                          power: float = 0.8, n_boot: int = 2000, seed: int = 0) -> float:
    """The difference (points) these very runs would detect at (``alpha``, ``power``): the paired
    bootstrap sd of the mean difference × (z(1 − α/2) + z(power)). The observed counterpart of
    :func:`spa_lite.embodied.budgets.budget_power` (it includes the seed variance and the pairing)."""
    p = paired_episodes(episodes, a, b, value)
    _, reps, _ = hierarchical_replicates((p[a] - p[b]).to_numpy(), p["task"].to_numpy(), p["seed"].to_numpy(),
                                         n_boot, seed)
    sd = reps.std(ddof=1) if reps.size > 1 else 0.0
    if sd == 0.0:  # no variation observed (e.g. both at 0 %): nothing to base a resolution on
        return float("nan")
    return float((z_quantile(1 - alpha / 2) + z_quantile(power)) * sd)


def compare_methods(episodes: pd.DataFrame, methods: list[str] | None = None, value: str = "success",
                    n_boot: int = 2000, level: float = 0.95, seed: int = 0) -> list[dict]:
    """Every pair of ``methods`` (default: all, in order of appearance): the paired difference
    of their mean success rates with its interval, the verdict, and the observed resolvable
    difference; Holm-corrected over the table's comparisons (``p_value``, ``p_holm``, ``resolved_holm``,
    ``holm_m``: :func:`spa_lite.stats.add_holm`)."""
    df = check_episodes(episodes)
    methods = list(dict.fromkeys(df["method"])) if methods is None else list(methods)
    out = []
    for i, a in enumerate(methods):
        for b in methods[i + 1:]:
            d = paired_success_difference(df, a, b, value, n_boot, level, seed)
            out.append({"a": a, "b": b, "difference": d.as_dict(),
                        "verdict": verdict(d, a, b, lower_is_better=False),
                        "resolvable_difference": resolvable_difference(df, a, b, value, n_boot=n_boot, seed=seed),
                        "unit": "percentage points of the mean success rate over tasks",
                        "p_value": d.p_value})
    return add_holm(out)


__all__ = ["EPISODE_COLUMNS", "UNIT", "RESAMPLE", "hierarchical_replicates", "hierarchical_bootstrap",
           "check_episodes", "success_interval", "method_intervals", "paired_episodes",
           "paired_success_difference", "resolvable_difference", "compare_methods"]
