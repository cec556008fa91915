"""The reproducibility report: every aggregate the paper prints against its recomputation.

Each printed number becomes a :class:`Check` holding the value recomputed under every candidate
convention (e.g. sample vs population std). :func:`evaluate` then decides, **per group**
(one table and one quantity, e.g. "tab:main-comparison std"), a single alternative
convention — the one that reproduces most cells of the group — so that no convention is tuned
per method. Status per cell:

* ``reproduced`` — the default convention gives the printed value within the rounding of the
  printed digits (tolerance = half a unit of the last printed digit);
* ``reproduced_with_convention`` — the group's alternative convention does (or truncation
  instead of rounding of the default value does), named in ``convention``;
* ``not_reproducible`` — neither; ``closest`` is the nearest value over all candidates.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from spa_lite.paper import metrics as M
from spa_lite.paper.tables import (MAIN_BENCHMARKS, MAIN_METHODS, VITB_METHODS, load_table,
                                   per_task_results)

STATUSES = ("reproduced", "reproduced_with_convention", "not_reproducible")
STD_CANDIDATES = {"runs,ddof=1": ("runs", 1), "runs,ddof=0": ("runs", 0),
                  "seeds,ddof=1": ("seeds", 1), "tasks,ddof=1": ("tasks", 1),
                  "task_std,ddof=1": ("task_std", 1), "pooled,ddof=1": ("pooled", 1)}
VC1_N = {"AD": 2, "MW": 5, "DMC": 5, "TF": 2}


@dataclass
class Check:
    """One printed aggregate and its recomputations under candidate conventions."""

    table: str  # source label, e.g. tab:main-comparison
    quantity: str  # what is printed: mean / std / mean_sr / mean_rank / mark / claim ...
    method: str
    cell: str  # row of the table (benchmark/suite, task, claim)
    printed: float | str  # the printed value (a mark is a string)
    decimals: int | None  # printed digits after the point (None for marks)
    candidates: dict = field(default_factory=dict)  # convention → recomputed value
    default: str = ""  # the default convention (a key of candidates)
    note: str = ""


def decimals_of(text: str) -> int:
    """Digits after the decimal point of a printed number (``'4.0'`` → 1)."""
    t = str(text).split("±")[0].strip()
    return len(t.split(".")[1]) if "." in t else 0


def _split(value):
    """A candidate is a value or ``(value, input_tol)``: recomputed from printed (rounded)
    inputs, whose rounding can move the result by up to ``input_tol``."""
    return value if isinstance(value, tuple) else (value, 0.0)


def _match(value, printed, decimals) -> bool:
    value, extra = _split(value)
    if decimals is None:
        return value == printed
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return False
    return abs(float(value) - float(printed)) <= 0.5 * 10.0 ** -decimals + extra + 1e-9


def _truncates(value, printed, decimals) -> bool:
    value = _split(value)[0]
    if decimals is None or value is None or not np.isfinite(value):
        return False
    f = 10.0 ** decimals
    return abs(math.floor(float(value) * f + 1e-9) / f - float(printed)) < 1e-9


def evaluate(checks: list[Check]) -> pd.DataFrame:
    """The report: one row per check, with the group's single alternative convention."""
    groups: dict[tuple, list[Check]] = {}
    for c in checks:
        groups.setdefault((c.table, c.quantity), []).append(c)
    rows = []
    for (table, quantity), cs in groups.items():
        counts: dict[str, int] = {}
        for c in cs:
            for k, v in c.candidates.items():
                if k != c.default and _match(v, c.printed, c.decimals):
                    counts[k] = counts.get(k, 0) + 1
        alt = max(sorted(counts), key=lambda k: counts[k]) if counts else None
        for c in cs:
            dv = c.candidates.get(c.default)
            if _match(dv, c.printed, c.decimals):
                status, conv = "reproduced", c.default
            elif alt is not None and _match(c.candidates.get(alt), c.printed, c.decimals):
                status, conv = "reproduced_with_convention", alt
            elif _truncates(dv, c.printed, c.decimals):
                status, conv = "reproduced_with_convention", c.default + ", truncated"
            else:
                status, conv = "not_reproducible", ""
            closest_k, closest_v = _closest(c)
            tol = None if c.decimals is None else 0.5 * 10.0 ** -c.decimals
            rows.append(dict(table=table, quantity=quantity, method=c.method, cell=c.cell,
                             printed=c.printed, recomputed=_split(dv)[0], default_convention=c.default,
                             status=status, convention=conv, closest=closest_v,
                             closest_convention=closest_k, tolerance=tol, note=c.note))
    return pd.DataFrame(rows)


def _closest(c: Check):
    if not c.candidates:
        return "", None
    if c.decimals is None:
        for k, v in c.candidates.items():
            if v == c.printed:
                return k, v
        return c.default, c.candidates.get(c.default)
    vals = {k: _split(v)[0] for k, v in c.candidates.items()}
    finite = {k: v for k, v in vals.items() if v is not None and np.isfinite(v)}
    if not finite:
        return "", None
    order = [c.default] + [k for k in finite if k != c.default]  # the default wins ties
    k = min((k for k in order if k in finite), key=lambda k: abs(finite[k] - float(c.printed)))
    return k, finite[k]


def summary(report: pd.DataFrame) -> pd.Series:
    """Count of checks per status (all three statuses present)."""
    return report["status"].value_counts().reindex(list(STATUSES), fill_value=0)


# --------------------------------------------------------------------------- building checks
def _bench_checks(table: str, printed: pd.DataFrame, long: pd.DataFrame, methods) -> list[Check]:
    """Per-benchmark mean and std of ``printed`` (an aggregate table) from per-task ``long``."""
    out = []
    bms = {k: M.benchmark_means(long, std=s, ddof=dd) for k, (s, dd) in STD_CANDIDATES.items()}
    idx = {k: b.set_index(["method", "benchmark", "suite"]) for k, b in bms.items()}
    for _, r in printed.iterrows():
        key = (r["method"], r["benchmark"], r["suite"])
        if r["method"] not in methods or r["status"] != "ok" or key not in idx["runs,ddof=1"].index:
            continue
        cell = f"{r['benchmark']} / {r['suite']}"
        d = decimals_of(r["value_raw"])
        mean = idx["runs,ddof=1"].loc[key, "mean"]
        out.append(Check(table, "mean", r["method"], cell, r["value"], d, {"per-task": mean},
                         "per-task", r["note"] or ""))
        if pd.notna(r["std"]):
            ds = decimals_of(str(r["value_raw"]).split("±")[1])
            cand = {k: idx[k].loc[key, "std"] for k in STD_CANDIDATES}
            out.append(Check(table, "std", r["method"], cell, r["std"], ds, cand, "runs,ddof=1"))
    return out


def _row_weighted_mean_sr(printed: pd.DataFrame) -> dict[str, dict[str, float]]:
    """Mean S.R. from the printed VC-1 row means: task-weighted (2/5/5/2) and plain average."""
    rows = printed[printed["benchmark"] == "VC-1"]
    out = {}
    for m, g in rows.groupby("method", sort=False):
        w = g["suite"].map(VC1_N)
        tol = 0.5 * 10.0 ** -min(decimals_of(t) for t in g["value_raw"])
        out[m] = {"printed rows, task-weighted": (float((g["value"] * w).sum() / w.sum()), tol),
                  "printed rows, suite average": (float(g["value"].mean()), tol)}
    return out


def _mean_sr_checks(table: str, printed: pd.DataFrame, long: pd.DataFrame | None,
                    default: str) -> list[Check]:
    out = []
    rows = _row_weighted_mean_sr(printed)
    srs = printed[printed["suite"] == "Mean S.R."]
    per_task = {}
    if long is not None:
        for w in M.WEIGHTINGS:
            for mi in ("zero", "drop"):
                per_task[f"per-task, {w}, missing={mi}"] = M.mean_success_rate(long, weighting=w, missing=mi)
    for _, r in srs.iterrows():
        cand = dict(rows.get(r["method"], {}))
        for k, s in per_task.items():
            if r["method"] in s.index:
                cand[k] = float(s[r["method"]])
        d = default if default in cand else "printed rows, task-weighted"
        out.append(Check(table, "mean_sr", r["method"], "Mean S.R.", r["value"],
                         decimals_of(r["value_raw"]), cand, d))
    return out


def _mark_checks(table: str, printed: pd.DataFrame, recomputed: dict | None = None,
                 lower_is_better=()) -> list[Check]:
    """Printed best/second marks vs marks of the printed (and recomputed) values per row.

    A table that marks nothing is skipped; one that never underlines marks the best only.
    """
    out = []
    if (printed["mark"] == "none").all():
        return out
    best_only = not (printed["mark"] == "second").any()
    fix = (lambda s: s.replace("second", "none")) if best_only else (lambda s: s)
    for cell, g in printed.groupby(["benchmark", "suite"], sort=False):
        hib = cell[1] not in lower_is_better
        g = g.set_index("method")
        from_printed = fix(M.marks(g["value"], higher_is_better=hib))
        rec = None
        if recomputed is not None and cell in recomputed:
            rec = fix(M.marks(recomputed[cell].reindex(g.index), higher_is_better=hib))
        for m in g.index:
            cand = {"printed values": from_printed[m]}
            if rec is not None:
                cand["recomputed values"] = rec[m]
            if g.loc[m, "mark"] == "none" and all(v == "none" for v in cand.values()):
                continue
            out.append(Check(table, "mark", m, f"{cell[0]} / {cell[1]}", g.loc[m, "mark"], None,
                             cand, "printed values"))
    return out


def build_checks() -> list[Check]:
    """Every check of the report, from the committed CSVs under ``data/paper``."""
    checks: list[Check] = []
    long = per_task_results()
    main = load_table("main_comparison")
    checks += _bench_checks("tab:main-comparison", main, long, MAIN_METHODS)
    checks += _mean_sr_checks("tab:main-comparison", main, long, "per-task, tasks, missing=zero")
    # Mean Rank
    pr = main[main["suite"] == "Mean Rank"].set_index("method")
    ranks = {f"tie={t}, missing={mi}": M.mean_rank(long, tie=t, missing=mi)
             for t in M.TIES for mi in M.MISSING}
    for m in MAIN_METHODS:
        checks.append(Check("tab:main-comparison", "mean_rank", m, "Mean Rank", pr.loc[m, "value"],
                            decimals_of(pr.loc[m, "value_raw"]),
                            {k: float(v[m]) for k, v in ranks.items()}, "tie=min, missing=zero"))
    # marks: from printed values and from the per-task recomputation
    bm = M.benchmark_means(long).set_index(["benchmark", "suite", "method"])["mean"]
    rec = {c: bm.xs(c, level=("benchmark", "suite")) for c in MAIN_BENCHMARKS}
    rec[("Overall", "Mean S.R.")] = M.mean_success_rate(long)
    rec[("Overall", "Mean Rank")] = M.mean_rank(long)
    checks += _mark_checks("tab:main-comparison", main, rec, lower_is_better=("Mean Rank",))
    checks += _claims(long, main)
    # ViT-B comparison and additional ablations, from the ViT-B rows of tab:appx-vc1
    vc1 = load_table("appx_vc1")
    for label, name in (("tab:vitb-compare", "vitb_compare"), ("tab:spa-mae-radio", "spa_mae_radio")):
        t = load_table(name)
        sub = vc1[vc1["method"].isin(t["method"].unique())]
        checks += _bench_checks(label, t, sub, set(t["method"]))
        checks += _mean_sr_checks(label, t, sub, "per-task, tasks, missing=zero")
        checks += _mark_checks(label, t[t["suite"] == "Mean S.R."])
    for label, name in (("tab:dataset-ablation", "dataset_ablation"), ("tab:mr_loss", "mr_loss")):
        t = load_table(name)
        checks += _mean_sr_checks(label, t, None, "printed rows, task-weighted")
        checks += _mark_checks(label, t[t["suite"] == "Mean S.R."])
    checks += _small_tables()
    return checks


def _claims(long: pd.DataFrame, main: pd.DataFrame) -> list[Check]:
    text = load_table("text_claims")
    vc1 = load_table("appx_vc1")
    pose = load_table("camera_pose")
    vitb = load_table("vitb_compare")
    out = []
    top3 = {f"tie={t}, missing={mi}": 100 * M.top_k_share(long, 3, tie=t, missing=mi)
            for t in M.TIES for mi in M.MISSING}
    vc1_sr = M.mean_success_rate(vc1)
    spa_rows = main[(main["method"] == "SPA") & (main["benchmark"] != "Overall")]
    rows_sr = _row_weighted_mean_sr(main)
    rows_sr_b = _row_weighted_mean_sr(vitb)
    claimed = {(c["claim"], c["method"]): float(c["printed"]) for _, c in text.iterrows()}
    for _, c in text.iterrows():
        m, p, d = c["method"], float(c["printed"]), int(c["decimals"])
        cand, default = {}, ""
        if c["claim"] == "top3_share":
            cand, default = {k: float(v[m]) for k, v in top3.items()}, "tie=min, missing=zero"
        elif c["claim"] == "best_or_second_benchmarks":
            n_printed = int(spa_rows["mark"].isin(["best", "second"]).sum())
            n_values = 0
            for cell in MAIN_BENCHMARKS:
                g = main[(main["benchmark"] == cell[0]) & (main["suite"] == cell[1])].set_index("method")
                n_values += M.marks(g["value"])["SPA"] in ("best", "second")
            cand, default = {"printed marks": n_printed, "marks of printed values": n_values}, "printed marks"
        elif c["claim"] == "vc1_mean_sr":
            cand = {"per-task": float(vc1_sr[m]), "printed rows, task-weighted":
                    (rows_sr.get(m) or rows_sr_b.get(m))["printed rows, task-weighted"]}
            default = "per-task"
        elif c["claim"] == "vc1_mean_sr_increase":
            a, ta = rows_sr["SPA"]["printed rows, task-weighted"]
            b, tb = rows_sr_b["SPA-B"]["printed rows, task-weighted"]
            cand = {"per-task": float(vc1_sr["SPA"] - vc1_sr["SPA-B"]),
                    "printed rows, task-weighted": (a - b, ta + tb),
                    "difference of the two printed values": claimed[("vc1_mean_sr", "SPA")]
                    - claimed[("vc1_mean_sr", "SPA-B")]}
            default = "per-task"
        elif c["claim"].startswith("pose_"):
            metric = "translation" if "translation" in c["claim"] else "rotation_rad"
            v = pose[pose["metric"] == metric].sort_values("value")["value"].to_numpy()
            cand = {"vs second-best": M.percent_reduction(v[0], v[1])}
            default = "vs second-best"
        elif c["claim"] == "total_tasks":
            cand = {"sum of n_tasks in tab:main-comparison": int(main.groupby(["benchmark", "suite"])["n_tasks"].first().sum()),
                    "distinct tasks in per-task tables": int(long[["benchmark", "suite", "task"]].drop_duplicates().shape[0])}
            default = "distinct tasks in per-task tables"
        out.append(Check(c["source"], c["claim"], m, c["statement"][:60], p, d, cand, default))
    return out


def _small_tables() -> list[Check]:
    out = []
    rw = load_table("real_world")
    tasks = rw[rw["benchmark"] == "Real-World"]
    means = tasks.groupby("method")["value"].mean()
    for _, r in rw[rw["suite"] == "Mean S.R."].iterrows():
        out.append(Check("tab:real-world", "mean_sr", r["method"], "Mean S.R.", r["value"],
                         decimals_of(r["value_raw"]), {"mean of tasks": float(means[r["method"]])},
                         "mean of tasks"))
    out += _mark_checks("tab:real-world", rw[rw["suite"] == "Mean S.R."])
    rl = load_table("appx_rl")
    for metric, g in rl.groupby("metric", sort=False):
        per = g[g["task"] != "Mean"].groupby("method")["value"].mean()
        for _, r in g[g["task"] == "Mean"].iterrows():
            out.append(Check("tab:appx-rl", f"mean_{metric}", r["method"], "Mean", r["value"],
                             decimals_of(r["value_raw"]), {"mean of tasks": float(per[r["method"]])},
                             "mean of tasks"))
        t = g.rename(columns={"task": "suite"}).assign(benchmark="Meta-World RL")
        out += [Check("tab:appx-rl", f"mark_{metric}", c.method, c.cell, c.printed, None, c.candidates,
                      c.default) for c in _mark_checks("tab:appx-rl", t)]
    for name, label, lower in (("grasp_accuracy", "tab:overall-grasp-accuracy", False),
                               ("camera_pose", "tab:camera-pose", True)):
        t = load_table(name)
        t = t.assign(benchmark=label, suite=t["metric"])
        out += _mark_checks(label, t, lower_is_better=tuple(t["suite"]) if lower else ())
    nr = load_table("abl_neural_rendering")
    mr = load_table("mr_loss").set_index(["method", "suite"])
    for _, r in nr[nr["method"] == "SPA"].iterrows():
        ref = mr.loc[("mr0.50-CD", r["suite"])]
        out.append(Check("tab:abl-neural-rendering", "same as tab:mr_loss last row", "SPA",
                         r["suite"], r["value"], decimals_of(r["value_raw"]),
                         {"tab:mr_loss mr0.50-CD": float(ref["value"])}, "tab:mr_loss mr0.50-CD"))
    out += _mark_checks("tab:abl-neural-rendering", nr)
    vb = load_table("vitb_compare").set_index(["method", "suite"])
    for _, r in load_table("spa_mae_radio").query("method == 'SPA-B'").iterrows():
        out.append(Check("tab:spa-mae-radio", "same as tab:vitb-compare", "SPA-B", r["suite"],
                         r["value"], decimals_of(r["value_raw"]),
                         {"tab:vitb-compare": float(vb.loc[("SPA-B", r["suite"]), "value"])},
                         "tab:vitb-compare"))
    return out


def consistency_report() -> pd.DataFrame:
    """Build and evaluate every check (see module docstring)."""
    return evaluate(build_checks())
