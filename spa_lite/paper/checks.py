"""The checks of the reproducibility report, built from the committed tables under ``data/paper``.

Every candidate that reads printed cells names them in ``Check.inputs`` (by the key of the
check of that cell, :func:`value_key`), so :func:`spa_lite.paper.consistency.evaluate` can
refuse to call a number reproduced when it was only recomputed from printed numbers that the
per-task data contradict, or from the numbers the statement itself quotes.
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from spa_lite.paper import metrics as M
from spa_lite.paper.check_record import Check, Key, decimals_of
from spa_lite.paper.tables import MAIN_BENCHMARKS, MAIN_METHODS, PAPER_DIR, load_table, per_task_results

STD_CANDIDATES = {"runs,ddof=1": ("runs", 1), "runs,ddof=0": ("runs", 0),
                  "seeds,ddof=1": ("seeds", 1), "tasks,ddof=1": ("tasks", 1),
                  "task_std,ddof=1": ("task_std", 1), "pooled,ddof=1": ("pooled", 1)}
# tab:main-comparison's Mean S.R. row is the sum of the 268 per-task means divided by 168, not
# by 268: found from the denominators the printed values imply (sum / printed lies within
# 167.98-168.03 for seven of ten methods, see data/paper/NOTES.md); tested as one candidate.
MAIN_MEAN_SR_DENOMINATOR = 168
DROPPED = "malformed cells dropped"


def value_key(table: str, method: str, benchmark: str, suite: str) -> Key:
    """The report key of the check of a printed aggregate cell (row ``benchmark / suite``)."""
    if suite == "Mean S.R.":
        return (table, "mean_sr", method, "Mean S.R.")
    if suite == "Mean Rank":
        return (table, "mean_rank", method, "Mean Rank")
    return (table, "mean", method, f"{benchmark} / {suite}")


def malformed(long: pd.DataFrame) -> pd.Series:
    """Per-task cells printed as malformed numbers (e.g. ``75..62``), as ``extract`` notes them."""
    if "note" not in long:
        return pd.Series(False, index=long.index)
    return long["note"].fillna("").astype(str).str.startswith("malformed")


def drop_malformed(long: pd.DataFrame) -> pd.DataFrame:
    """The same frame with every malformed cell treated as missing (its value NaN)."""
    return long.assign(value=long["value"].where(~malformed(long)))


def copied_blocks(long: pd.DataFrame) -> pd.DataFrame:
    """(method, benchmark, suite) blocks whose every per-task value equals another method's.

    Columns ``method, copy_of, benchmark, suite, n_values`` (one row per method and block;
    a pair of identical blocks gives two rows). MoCoV3 = MVP on VC-1 DMC and TF.
    """
    d = long.dropna(subset=["value"])
    d = d.assign(view=d["view"].fillna("") if "view" in d else "", seed=d["seed"].astype("Int64").fillna(-1))
    d = d.sort_values(["benchmark", "suite", "method", "task", "seed", "view"], kind="stable")
    items = zip(d["benchmark"], d["suite"], d["method"], zip(d["task"], d["seed"], d["view"], d["value"]))
    blocks: dict[tuple, dict[str, list]] = {}
    for b, s, m, item in items:
        blocks.setdefault((b, s), {}).setdefault(m, []).append(item)
    rows = []
    for (b, s), per_method in blocks.items():
        for m, v in per_method.items():
            for o, w in per_method.items():
                if o != m and v == w:
                    rows.append(dict(method=m, copy_of=o, benchmark=b, suite=s, n_values=len(v)))
    return pd.DataFrame(rows, columns=["method", "copy_of", "benchmark", "suite", "n_values"])


# --------------------------------------------------------------------------- aggregates
def _bench_checks(table: str, printed: pd.DataFrame, long: pd.DataFrame, methods) -> list[Check]:
    """Per-benchmark mean and std of ``printed`` (an aggregate table) from per-task ``long``."""
    out = []
    stds = dict(STD_CANDIDATES)
    frames = {k: long for k in stds}
    if malformed(long).any():  # the reading that drops a malformed cell, beside the repaired one
        stds[f"runs,ddof=1, {DROPPED}"] = ("runs", 1)
        frames[f"runs,ddof=1, {DROPPED}"] = drop_malformed(long)
    idx = {k: M.benchmark_means(frames[k], std=s, ddof=dd).set_index(["method", "benchmark", "suite"])
           [["mean", "std"]].to_dict("index") for k, (s, dd) in stds.items()}
    for _, r in printed.iterrows():
        key = (r["method"], r["benchmark"], r["suite"])
        if r["method"] not in methods or r["status"] != "ok" or key not in idx["runs,ddof=1"]:
            continue
        cell = f"{r['benchmark']} / {r['suite']}"
        means = {"per-task": idx["runs,ddof=1"][key]["mean"]}
        if len(idx) > len(STD_CANDIDATES):
            means[f"per-task, {DROPPED}"] = idx[f"runs,ddof=1, {DROPPED}"][key]["mean"]
        out.append(Check(table, "mean", r["method"], cell, r["value"], decimals_of(r["value_raw"]),
                         means, "per-task", r["note"] or ""))
        if pd.notna(r["std"]):
            ds = decimals_of(str(r["value_raw"]).split("±")[1])
            cand = {k: idx[k][key]["std"] for k in idx}
            out.append(Check(table, "std", r["method"], cell, r["std"], ds, cand, "runs,ddof=1"))
    return out


def _printed_rows_mean_sr(table: str, printed: pd.DataFrame) -> dict[str, tuple[dict, tuple]]:
    """Mean S.R. per method from the printed benchmark rows of ``printed``: weighted by the
    rows' task counts, and the plain row average (an OOM row counts 0 %). Returns
    ``method → ({convention: (value, input_tol)}, keys of the rows read)``."""
    rows = printed[printed["benchmark"] != "Overall"]
    out = {}
    for m, g in rows.groupby("method", sort=False):
        ok = g["value"].notna()
        v = g["value"].fillna(0.0)
        w = g["n_tasks"].astype(float)
        tol = 0.5 * 10.0 ** -min(decimals_of(t) for t in g.loc[ok, "value_raw"])
        keys = tuple(value_key(table, m, b, s) for b, s in zip(g.loc[ok, "benchmark"], g.loc[ok, "suite"]))
        out[m] = ({"printed rows, task-weighted": (float((v * w).sum() / w.sum()), tol),
                   "printed rows, suite average": (float(v.mean()), tol)}, keys)
    return out


def _main_mean_sr_sums(table: str, long: pd.DataFrame, printed: pd.DataFrame):
    """Sum of the per-task means (OOM = 0) per method, and the same with every copied block
    (see :func:`copied_blocks`) replaced by its printed row mean × task count."""
    tm = M.task_means(long, missing="zero")
    total = tm.groupby("method", sort=False)["value"].sum()
    pr = printed.set_index(["method", "benchmark", "suite"])
    fixed, tol, keys = total.copy(), {m: 0.0 for m in total.index}, {m: () for m in total.index}
    for _, b in copied_blocks(long).drop_duplicates(["method", "benchmark", "suite"]).iterrows():
        m, cell = b["method"], (b["benchmark"], b["suite"])
        block = tm[(tm["method"] == m) & (tm["benchmark"] == cell[0]) & (tm["suite"] == cell[1])]
        p = pr.loc[(m, *cell)]
        fixed[m] += float(p["value"]) * len(block) - float(block["value"].sum())
        tol[m] += len(block) * 0.5 * 10.0 ** -decimals_of(p["value_raw"])
        keys[m] += (value_key(table, m, *cell),)
    return total, fixed, tol, keys


def _mean_sr_checks(table: str, printed: pd.DataFrame, long: pd.DataFrame | None, default: str,
                    denominator: int | None = None) -> list[Check]:
    out = []
    rows = _printed_rows_mean_sr(table, printed)
    per_task = {}
    if long is not None:
        for w in M.WEIGHTINGS:
            for mi in ("zero", "drop"):
                per_task[f"per-task, {w}, missing={mi}"] = M.mean_success_rate(long, weighting=w, missing=mi)
        if malformed(long).any():
            per_task[f"per-task, tasks, {DROPPED}"] = M.mean_success_rate(drop_malformed(long), missing="drop")
    if denominator is not None:
        total, fixed, fix_tol, fix_keys = _main_mean_sr_sums(table, long, printed)
        n = long[["benchmark", "suite", "task"]].drop_duplicates().shape[0]
        conv = f"per-task sum / {denominator} (= {n}/{denominator} = {n / denominator:.3f} x task mean)"
    for _, r in printed[printed["suite"] == "Mean S.R."].iterrows():
        m = r["method"]
        cand, keys = rows.get(m, ({}, ()))
        cand = dict(cand)
        inputs = {k: keys for k in cand}
        for k, s in per_task.items():
            if m in s.index:
                cand[k] = float(s[m])
        note = ""
        if denominator is not None and m in total.index:
            cand[conv] = float(total[m] / denominator)
            if fix_keys[m]:
                cand[f"{conv}, copied blocks as printed"] = (float(fixed[m] / denominator),
                                                             fix_tol[m] / denominator)
                inputs[f"{conv}, copied blocks as printed"] = fix_keys[m]
            note = f"implied denominator: sum of the {n} per-task means / printed = {total[m] / r['value']:.2f}"
            if fix_keys[m]:
                note += f" ({fixed[m] / r['value']:.2f} with its copied blocks as printed)"
        d = default if default in cand else "printed rows, task-weighted"
        no_data = long is None or m not in set(long["method"])  # e.g. SPA-MAE: no per-task rows
        out.append(Check(table, "mean_sr", m, "Mean S.R.", r["value"], decimals_of(r["value_raw"]),
                         cand, d, note, inputs, finest=keys if no_data else ()))
    return out


def _mark_checks(table: str, printed: pd.DataFrame, recomputed: dict | None = None,
                 lower_is_better=(), key=value_key, quantity: str = "mark") -> list[Check]:
    """Printed best/second marks vs marks of the printed (and recomputed) values per row.

    ``key(table, method, benchmark, suite)`` names the check of each printed value (the
    inputs of the "printed values" candidate). A table that marks nothing is skipped; one
    that never underlines marks the best only.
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
        read = tuple(key(table, m, *cell) for m in g.index[g["value"].notna()])
        rec = None
        if recomputed is not None and cell in recomputed:
            rec = fix(M.marks(recomputed[cell].reindex(g.index), higher_is_better=hib))
        for m in g.index:
            cand = {"printed values": from_printed[m]}
            if rec is not None:
                cand["recomputed values"] = rec[m]
            if g.loc[m, "mark"] == "none" and all(v == "none" for v in cand.values()):
                continue
            out.append(Check(table, quantity, m, f"{cell[0]} / {cell[1]}", g.loc[m, "mark"], None,
                             cand, "printed values", inputs={"printed values": read}))
    return out


def build_checks(paper_dir: str | Path = PAPER_DIR) -> list[Check]:
    """Every check of the report, from the CSVs under ``paper_dir`` (default: the committed ``data/paper``)."""
    checks: list[Check] = []
    long = per_task_results(paper_dir=paper_dir)
    main = load_table("main_comparison", paper_dir)
    label = "tab:main-comparison"
    checks += _bench_checks(label, main, long, MAIN_METHODS)
    checks += _mean_sr_checks(label, main, long, "per-task, tasks, missing=zero",
                              denominator=MAIN_MEAN_SR_DENOMINATOR)
    pr = main[main["suite"] == "Mean Rank"].set_index("method")
    ranks = {f"tie={t}, missing={mi}": M.mean_rank(long, tie=t, missing=mi)
             for t in M.TIES for mi in M.MISSING}
    for m in MAIN_METHODS:
        checks.append(Check(label, "mean_rank", m, "Mean Rank", pr.loc[m, "value"],
                            decimals_of(pr.loc[m, "value_raw"]),
                            {k: float(v[m]) for k, v in ranks.items()}, "tie=min, missing=zero"))
    bm = M.benchmark_means(long).set_index(["benchmark", "suite", "method"])["mean"]
    rec = {c: bm.xs(c, level=("benchmark", "suite")) for c in MAIN_BENCHMARKS}
    rec[("Overall", "Mean S.R.")] = M.mean_success_rate(long)
    rec[("Overall", "Mean Rank")] = M.mean_rank(long)
    checks += _mark_checks(label, main, rec, lower_is_better=("Mean Rank",))
    checks += _claims(long, main, rec, paper_dir)
    vc1 = load_table("appx_vc1", paper_dir)
    for label, name in (("tab:vitb-compare", "vitb_compare"), ("tab:spa-mae-radio", "spa_mae_radio")):
        t = load_table(name, paper_dir)
        sub = vc1[vc1["method"].isin(t["method"].unique())]
        checks += _bench_checks(label, t, sub, set(t["method"]))
        checks += _mean_sr_checks(label, t, sub, "per-task, tasks, missing=zero")
        checks += _mark_checks(label, t[t["suite"] == "Mean S.R."],
                               {("Overall", "Mean S.R."): M.mean_success_rate(sub)})
    for label, name in (("tab:dataset-ablation", "dataset_ablation"), ("tab:mr_loss", "mr_loss")):
        t = load_table(name, paper_dir)  # no per-task data: the printed rows are the finest numbers
        checks += _mean_sr_checks(label, t, None, "printed rows, task-weighted")
        checks += _mark_checks(label, t[t["suite"] == "Mean S.R."])
    checks += _small_tables(paper_dir)
    return checks


# --------------------------------------------------------------------------- text and small tables
def _best_or_second(c, main: pd.DataFrame, rec: dict) -> list[Check]:
    """"SPA achieves the best or second-best mean success rate in 11 of 13 benchmarks": counted
    from the values (printed, and recomputed from the per-task data), and — labelled as such —
    from the printed bold/underline marks."""
    label, n_printed, n_per_task, read, marked = "tab:main-comparison", 0, 0, [], []
    for cell in MAIN_BENCHMARKS:
        g = main[(main["benchmark"] == cell[0]) & (main["suite"] == cell[1])].set_index("method")
        n_printed += M.marks(g["value"])["SPA"] in ("best", "second")
        n_per_task += M.marks(rec[cell])["SPA"] in ("best", "second")
        read += [value_key(label, m, *cell) for m in g.index[g["value"].notna()]]
        if g.loc["SPA", "mark"] in ("best", "second"):
            marked.append((label, "mark", "SPA", f"{cell[0]} / {cell[1]}"))
    where = (c["source"], c["method"], c["statement"][:60], float(c["printed"]), int(c["decimals"]))
    return [Check(where[0], c["claim"], *where[1:],
                  {"printed values": n_printed, "per-task values": n_per_task},
                  "printed values", inputs={"printed values": tuple(read)}),
            Check(where[0], f"{c['claim']}, printed marks", *where[1:], {"printed marks": len(marked)},
                  "printed marks", "the claim counted from the bold/underline marks instead of the values",
                  inputs={"printed marks": tuple(marked)})]


def _claims(long: pd.DataFrame, main: pd.DataFrame, rec: dict, paper_dir) -> list[Check]:
    text = load_table("text_claims", paper_dir)
    vc1 = load_table("appx_vc1", paper_dir)
    pose = load_table("camera_pose", paper_dir)
    vitb = load_table("vitb_compare", paper_dir)
    top3 = {f"tie={t}, missing={mi}": 100 * M.top_k_share(long, 3, tie=t, missing=mi)
            for t in M.TIES for mi in M.MISSING}
    vc1_sr = M.mean_success_rate(vc1)
    rows_l = _printed_rows_mean_sr("tab:main-comparison", main[main["benchmark"] == "VC-1"])
    rows_b = _printed_rows_mean_sr("tab:vitb-compare", vitb)
    keys = {(c["claim"], c["method"]): (c["source"], c["claim"], c["method"], c["statement"][:60])
            for _, c in text.iterrows()}
    claimed = {(c["claim"], c["method"]): float(c["printed"]) for _, c in text.iterrows()}
    out = []
    for _, c in text.iterrows():
        m, p, d = c["method"], float(c["printed"]), int(c["decimals"])
        cand, default, inputs, quotes = {}, "", {}, ()
        if c["claim"] == "top3_share":
            cand, default = {k: float(v[m]) for k, v in top3.items()}, "tie=min, missing=zero"
        elif c["claim"] == "best_or_second_benchmarks":
            out += _best_or_second(c, main, rec)
            continue
        elif c["claim"] == "vc1_mean_sr":
            rows, read = rows_l.get(m) or rows_b.get(m)
            cand = {"per-task": float(vc1_sr[m]),
                    "printed rows, task-weighted": rows["printed rows, task-weighted"]}
            default, inputs = "per-task", {"printed rows, task-weighted": read}
        elif c["claim"] == "vc1_mean_sr_increase":  # "increases by 4.16 (73.66 -> 77.82)"
            (ra, ka), (rb, kb) = rows_l["SPA"], rows_b["SPA-B"]
            a, ta = ra["printed rows, task-weighted"]
            b, tb = rb["printed rows, task-weighted"]
            quotes = (keys[("vc1_mean_sr", "SPA")], keys[("vc1_mean_sr", "SPA-B")])
            cand = {"per-task": float(vc1_sr["SPA"] - vc1_sr["SPA-B"]),
                    "printed rows, task-weighted": (a - b, ta + tb),
                    "difference of the two printed values": claimed[("vc1_mean_sr", "SPA")]
                    - claimed[("vc1_mean_sr", "SPA-B")]}
            default = "per-task"
            inputs = {"printed rows, task-weighted": ka + kb, "difference of the two printed values": quotes}
        elif c["claim"].startswith("pose_"):
            metric = "translation" if "translation" in c["claim"] else "rotation_rad"
            r = pose[pose["metric"] == metric].sort_values("value")
            cand = {"vs second-best": M.percent_reduction(r["value"].iloc[0], r["value"].iloc[1])}
            default = "vs second-best"
            inputs = {default: tuple(("tab:camera-pose", "value", x, metric) for x in r["method"].iloc[:2])}
        elif c["claim"] == "total_tasks":
            n = main.groupby(["benchmark", "suite"], sort=False)["n_tasks"].first()
            distinct = long[["benchmark", "suite", "task"]].drop_duplicates().shape[0]
            cand = {"sum of n_tasks in tab:main-comparison": int(n.sum()),
                    "distinct tasks in per-task tables": int(distinct)}
            default = "distinct tasks in per-task tables"
            inputs = {"sum of n_tasks in tab:main-comparison": tuple(
                ("tab:main-comparison", "n_tasks", "all", f"{b} / {s}") for b, s in n.index)}
        out.append(Check(c["source"], c["claim"], m, c["statement"][:60], p, d, cand, default,
                         inputs=inputs, quotes=quotes))
    return out


def _small_tables(paper_dir) -> list[Check]:
    out = []
    rw = load_table("real_world", paper_dir)
    means = rw[rw["benchmark"] == "Real-World"].groupby("method")["value"].mean()
    for _, r in rw[rw["suite"] == "Mean S.R."].iterrows():
        out.append(Check("tab:real-world", "mean_sr", r["method"], "Mean S.R.", r["value"],
                         decimals_of(r["value_raw"]), {"mean of tasks": float(means[r["method"]])},
                         "mean of tasks"))
    out += _mark_checks("tab:real-world", rw[rw["suite"] == "Mean S.R."])
    rl = load_table("appx_rl", paper_dir)
    for metric, g in rl.groupby("metric", sort=False):
        per = g[g["task"] != "Mean"].groupby("method")["value"].mean()
        for _, r in g[g["task"] == "Mean"].iterrows():
            out.append(Check("tab:appx-rl", f"mean_{metric}", r["method"], "Mean", r["value"],
                             decimals_of(r["value_raw"]), {"mean of tasks": float(per[r["method"]])},
                             "mean of tasks"))
        t = g.rename(columns={"task": "suite"}).assign(benchmark="Meta-World RL")

        def key(table, m, b, s, metric=metric):
            return (table, f"mean_{metric}", m, "Mean") if s == "Mean" else (table, f"value_{metric}", m, s)

        out += _mark_checks("tab:appx-rl", t, {("Meta-World RL", "Mean"): per}, key=key,
                            quantity=f"mark_{metric}")
    for name, label, lower in (("grasp_accuracy", "tab:overall-grasp-accuracy", False),
                               ("camera_pose", "tab:camera-pose", True)):
        t = load_table(name, paper_dir)
        t = t.assign(benchmark=label, suite=t["metric"])
        out += _mark_checks(label, t, lower_is_better=tuple(t["suite"]) if lower else (),
                            key=lambda table, m, b, s: (table, "value", m, s))
    nr = load_table("abl_neural_rendering", paper_dir)
    mr = load_table("mr_loss", paper_dir).set_index(["method", "suite"])
    for _, r in nr[nr["method"] == "SPA"].iterrows():
        conv = "tab:mr_loss mr0.50-CD"
        out.append(Check("tab:abl-neural-rendering", "same as tab:mr_loss last row", "SPA",
                         r["suite"], r["value"], decimals_of(r["value_raw"]),
                         {conv: float(mr.loc[("mr0.50-CD", r["suite"]), "value"])}, conv,
                         inputs={conv: (value_key("tab:mr_loss", "mr0.50-CD", r["benchmark"], r["suite"]),)}))
    out += _mark_checks("tab:abl-neural-rendering", nr)
    vb = load_table("vitb_compare", paper_dir).set_index(["method", "suite"])
    for _, r in load_table("spa_mae_radio", paper_dir).query("method == 'SPA-B'").iterrows():
        conv = "tab:vitb-compare"
        out.append(Check("tab:spa-mae-radio", "same as tab:vitb-compare", "SPA-B", r["suite"],
                         r["value"], decimals_of(r["value_raw"]),
                         {conv: float(vb.loc[("SPA-B", r["suite"]), "value"])}, conv,
                         inputs={conv: (value_key(conv, "SPA-B", r["benchmark"], r["suite"]),)}))
    return out
