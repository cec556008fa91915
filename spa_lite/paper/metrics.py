"""Aggregates of long-format success-rate results: benchmark means ± std, Mean S.R., ranks.

Input: a long frame with columns ``benchmark, suite, task, method, seed, value`` (+ optional
``view``); ``value`` is a success rate in percent, NaN for a missing/OOM entry; ``seed`` may be
empty (one run, e.g. RLBench's fixed split). The paper's tables and our own embodied results
use the same schema, so the same functions serve both.

Conventions the paper does not state are parameters (defaults are the ones that reproduce the
paper's printed numbers; see ``notebooks/05_paper_figures.ipynb`` and ``data/paper/NOTES.md``):

* ``benchmark_means(std=...)``: ``"runs"`` (default) — per run (a seed, or a (seed, view) pair
  where the benchmark has camera views, as Franka Kitchen), average over the benchmark's tasks,
  then mean and std across runs; ``"seeds"`` — the same with views averaged inside each seed
  first; ``"tasks"`` — std across the tasks'
  seed-means; ``"task_std"`` — average over tasks of each task's std across seeds;
  ``"pooled"`` — std over all (task, seed) values. ``ddof`` 1 (sample std, default) or 0.
* ``mean_success_rate(weighting=...)``: ``"tasks"`` (default, "the average success rate across
  all tasks") or ``"suites"`` / ``"benchmarks"`` (average of the row means).
* ranks: one rank per task (views and seeds averaged first); ``tie`` in
  {"min" (default), "average", "dense", "max"}; ``missing`` (OOM) in {"zero" (default: an OOM
  task counts as 0 % success and ties with other 0 % methods), "worst", "drop"}.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import stats

from spa_lite.utils.validate import check_choice, check_range

TASK_KEYS = ("benchmark", "suite", "task")
BENCH_KEYS = ("benchmark", "suite")
STD_CONVENTIONS = ("runs", "seeds", "tasks", "task_std", "pooled")
WEIGHTINGS = ("tasks", "suites", "benchmarks")
TIES = ("min", "average", "dense", "max")
MISSING = ("worst", "drop", "zero")
_REQUIRED = ("benchmark", "suite", "task", "method", "seed", "value")


def _prep(df: pd.DataFrame) -> pd.DataFrame:
    """Check the schema; empty seeds become -1 (a single run) and views '' so groupby keeps them."""
    if not isinstance(df, pd.DataFrame):
        raise ValueError(f"df must be a pandas DataFrame, got {type(df).__name__}")
    miss = [c for c in _REQUIRED if c not in df.columns]
    if miss:
        raise ValueError(f"df is missing columns {miss}; required: {list(_REQUIRED)}")
    out = df.copy()
    out["seed"] = pd.array(out["seed"], dtype="Int64").fillna(-1).astype(int)
    out["view"] = out["view"].fillna("").astype(str) if "view" in out else ""
    out["value"] = pd.to_numeric(out["value"], errors="raise").astype(float)
    for c in ("benchmark", "suite", "task", "method"):
        out[c] = out[c].astype(str)
    return out


def task_means(df: pd.DataFrame, missing: str = "worst") -> pd.DataFrame:
    """One row per (method, task): the mean over seeds and views (NaN if all missing).

    ``missing="zero"`` counts missing entries as 0 % success before averaging.
    """
    check_choice("missing", missing, MISSING)
    d = _prep(df)
    if missing == "zero":
        d["value"] = d["value"].fillna(0.0)
    g = d.groupby(["method", *TASK_KEYS], sort=False)["value"]
    return g.mean().rename("value").reset_index()


def benchmark_means(df: pd.DataFrame, std: str = "runs", ddof: int = 1,
                    by: tuple[str, ...] = BENCH_KEYS) -> pd.DataFrame:
    """Mean ± std per (method, benchmark, suite); columns ``mean, std, n_tasks, n_seeds``.

    A (method, benchmark) block with every value missing gets ``mean`` NaN and
    ``status='missing'`` (the paper's OOM cells). A block with a single run (or task) has std 0.
    """
    check_choice("std", std, STD_CONVENTIONS)
    check_choice("ddof", ddof, (0, 1))
    d = _prep(df)
    keys = ["method", *by]
    task = list(dict.fromkeys([*keys, *TASK_KEYS]))  # one row per (block, task)
    out = d.groupby(keys, sort=False).agg(n_seeds=("seed", "nunique"))
    out.insert(0, "n_tasks", d.drop_duplicates(task).groupby(keys, sort=False).size())
    gv = d.dropna(subset=["value"])
    per_task = gv.groupby(task, sort=False)["value"].mean()
    if std in ("runs", "seeds"):
        run = ["seed", "view"] if std == "runs" else ["seed"]
        per_run = gv.groupby([*keys, *run], sort=False)["value"].mean()  # tasks averaged within each run
        spread = per_run.groupby(level=keys, sort=False)
        mean = spread.mean()
    else:
        mean = per_task.groupby(level=keys, sort=False).mean()
        if std == "tasks":
            spread = per_task.groupby(level=keys, sort=False)
        else:
            per_seed = gv.groupby(list(dict.fromkeys([*task, "seed"])), sort=False)["value"].mean()
            if std == "pooled":
                spread = per_seed.groupby(level=keys, sort=False)
            else:  # task_std: each task's std across seeds, averaged over the tasks
                ts = per_seed.groupby(level=task, sort=False).std(ddof=ddof).fillna(0.0)
                spread = None
                s = ts.groupby(level=keys, sort=False).mean()
    if spread is not None:
        n = spread.size()
        s = spread.std(ddof=ddof).where(n > ddof, 0.0)
    out["mean"] = mean
    out["std"] = s
    out["status"] = np.where(out["mean"].notna(), "ok", "missing")
    out = out.reset_index()
    out[["n_tasks", "n_seeds"]] = out[["n_tasks", "n_seeds"]].astype(int)
    return out[[*keys, "n_tasks", "n_seeds", "mean", "std", "status"]]


def _std(x: np.ndarray, ddof: int) -> float:
    return float(np.std(x, ddof=ddof)) if len(x) > ddof else 0.0


def mean_success_rate(df: pd.DataFrame, weighting: str = "tasks", missing: str = "zero",
                      by: tuple[str, ...] = BENCH_KEYS) -> pd.Series:
    """Mean S.R. per method: the average over all tasks (``weighting="tasks"``) or over the
    benchmark rows (``"suites"``: each (benchmark, suite) row once; ``"benchmarks"``: each
    benchmark once, its suites averaged first). ``missing``: "zero" counts an OOM task as 0 %,
    "drop" (or "worst") averages over the tasks the method has.
    """
    check_choice("weighting", weighting, WEIGHTINGS)
    check_choice("missing", missing, MISSING)
    tm = task_means(df, missing="zero" if missing == "zero" else "drop")
    tm = tm.dropna(subset=["value"])
    if weighting == "tasks":
        out = tm.groupby("method", sort=False)["value"].mean()
    else:
        rows = tm.groupby(["method", *by], sort=False)["value"].mean().reset_index()
        if weighting == "benchmarks":
            rows = rows.groupby(["method", "benchmark"], sort=False)["value"].mean().reset_index()
        out = rows.groupby("method", sort=False)["value"].mean()
    return out.rename("mean_success_rate")


def task_ranks(df: pd.DataFrame, tie: str = "min", missing: str = "zero",
               higher_is_better: bool = True, decimals: int | None = None) -> pd.DataFrame:
    """Rank of each method on each task (1 = best) from the seed/view-averaged task means.

    ``tie``: how equal means share ranks (pandas ``rank`` methods: min / average / dense / max).
    ``missing``: "worst" ranks a missing method after every present one (ties among the
    missing follow ``tie``); "drop" leaves it out of that task; "zero" counts it as 0 %.
    ``decimals``: round task means before ranking (None: exact).
    Columns: ``method, benchmark, suite, task, value, rank, n_methods``.
    """
    check_choice("tie", tie, TIES)
    check_choice("missing", missing, MISSING)
    if decimals is not None:
        check_range("decimals", decimals, 0, 10, integer=True)
    tm = task_means(df, missing=missing)
    if decimals is not None:
        tm["value"] = tm["value"].round(decimals)
    score = tm["value"] if higher_is_better else -tm["value"]
    if missing == "worst":
        score = score.fillna(-np.inf)
    else:
        tm = tm[score.notna()].copy()
        score = score[score.notna()]
    tm["_score"] = score
    tm["rank"] = tm.groupby(list(TASK_KEYS), sort=False)["_score"].rank(method=tie, ascending=False)
    tm["n_methods"] = tm.groupby(list(TASK_KEYS), sort=False)["method"].transform("size")
    return tm.drop(columns="_score")


def mean_rank(df: pd.DataFrame, **rank_kw) -> pd.Series:
    """Mean over tasks of each method's rank (lower is better); see :func:`task_ranks`."""
    return task_ranks(df, **rank_kw).groupby("method", sort=False)["rank"].mean().rename("mean_rank")


def top_k_share(df: pd.DataFrame, k: int = 3, **rank_kw) -> pd.Series:
    """Share (0–1) of each method's tasks on which its rank is ≤ k."""
    check_range("k", k, 1, integer=True)
    r = task_ranks(df, **rank_kw)
    return r.assign(top=r["rank"] <= k).groupby("method", sort=False)["top"].mean().rename(f"top{k}_share")


def rank_distribution(df: pd.DataFrame, max_rank: int = 3, **rank_kw) -> pd.DataFrame:
    """Per method, the share of tasks at rank 1, 2, ..., ``max_rank`` and ≥ ``max_rank + 1``.

    Non-integer ranks (``tie="average"``) are floored into their bin.
    """
    check_range("max_rank", max_rank, 1, integer=True)
    r = task_ranks(df, **rank_kw)
    b = np.minimum(np.floor(r["rank"].to_numpy()), max_rank + 1).astype(int)
    labels = [str(i) for i in range(1, max_rank + 1)] + [f"≥{max_rank + 1}"]
    r = r.assign(bin=pd.Categorical([labels[i - 1] for i in b], categories=labels))
    out = pd.crosstab(r["method"], r["bin"], normalize="index", dropna=False)
    return out.reindex(columns=labels, fill_value=0.0)


def marks(values: pd.Series, higher_is_better: bool = True, decimals: int | None = None) -> pd.Series:
    """'best' / 'second' / 'none' for a row of values (ties share the mark; NaN → 'none')."""
    v = values.astype(float)
    if decimals is not None:
        v = v.round(decimals)
    v = v if higher_is_better else -v
    distinct = sorted(set(v.dropna()), reverse=True)
    best = distinct[0] if distinct else None
    second = distinct[1] if len(distinct) > 1 else None
    return v.map(lambda x: "best" if x == best else ("second" if x == second else "none"))


def percent_reduction(best: float, reference: float) -> float:
    """Relative reduction of an error, in percent: 100 · (reference − best) / reference."""
    if reference == 0:
        raise ValueError(f"reference={reference!r} must be non-zero")
    return 100.0 * (reference - best) / reference


def correlation(x, y) -> dict:
    """Pearson and Spearman coefficients with two-sided p-values between two sequences."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"x and y must be 1-D of equal length, got shapes {x.shape} and {y.shape}")
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3:
        raise ValueError(f"need at least 3 finite pairs, got n={int(ok.sum())}")
    pr = stats.pearsonr(x[ok], y[ok])
    sr = stats.spearmanr(x[ok], y[ok])
    return dict(pearson_r=float(pr[0]), pearson_p=float(pr[1]), spearman_r=float(sr[0]),
                spearman_p=float(sr[1]), n=int(ok.sum()))
