"""The paper's tables recomputed from per-task results, in the paper's printed shape.

These functions take any long-format frame (the paper's, or ours from the embodied
evaluation), so the same table can be printed for our own runs.
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from spa_lite.utils.paths import REPO_ROOT, repo_path  # noqa: F401  (re-exported)
from spa_lite.paper import metrics as M
from spa_lite.paper.tables import MAIN_BENCHMARKS, load_table
from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_csv, atomic_write_json

VC1_N = {"AD": 2, "MW": 5, "DMC": 5, "TF": 2}


def _fmt(mean, std, decimals):
    if pd.isna(mean):
        return "OOM"
    return f"{mean:.{decimals}f}" if pd.isna(std) else f"{mean:.{decimals}f}±{std:.{decimals}f}"


def comparison_table(long: pd.DataFrame, methods, rows=MAIN_BENCHMARKS, decimals: int = 1,
                     std: str = "runs", ddof: int = 1, mean_rank: bool = True) -> pd.DataFrame:
    """Rows ``benchmark / suite (n)``, columns = methods, cells ``mean±std`` (``mean`` only for
    single-run benchmarks), then Mean S.R. and (optionally) Mean Rank, as in
    tab:main-comparison / tab:vitb-compare. ``rows=None`` takes the frame's own rows."""
    bm = M.benchmark_means(long, std=std, ddof=ddof)
    rows = list(rows) if rows is not None else list(bm[["benchmark", "suite"]].drop_duplicates()
                                                    .itertuples(index=False, name=None))
    out = {}
    for b, s in rows:
        g = bm[(bm["benchmark"] == b) & (bm["suite"] == s)].set_index("method")
        if g.empty:
            continue
        single = (g["n_seeds"] <= 1).all()
        n = int(g["n_tasks"].max())
        label = f"{b} / {s} ({n})" if b != s else f"{b} ({n})"
        out[label] = {m: _fmt(g.loc[m, "mean"], None if single else g.loc[m, "std"], decimals)
                      if m in g.index else "" for m in methods}
    sr = M.mean_success_rate(long)
    out["Mean S.R."] = {m: f"{sr[m]:.2f}" if m in sr.index else "" for m in methods}
    if mean_rank:
        mr = M.mean_rank(long)
        out["Mean Rank"] = {m: f"{mr[m]:.2f}" if m in mr.index else "" for m in methods}
    return pd.DataFrame(out).T[list(methods)]


def printed_table(name: str, methods) -> pd.DataFrame:
    """An aggregate table as printed in the paper (cells ``mean±std``), for side-by-side views."""
    t = load_table(name)
    t = t.assign(row=[f"{b} / {s}" if b != s else str(b) for b, s in zip(t["benchmark"], t["suite"])])
    return t.pivot_table(index="row", columns="method", values="value_raw", aggfunc="first",
                         sort=False)[list(methods)]


def ablation_mean_sr() -> pd.DataFrame:
    """The VC-1 Mean S.R. column of the ablation tables, printed vs recomputed from the printed
    row means (task-weighted 2/5/5/2 over AD, MW, DMC, TF) — all these tables allow."""
    rows = []
    for label, name in (("tab:dataset-ablation", "dataset_ablation"), ("tab:mr_loss", "mr_loss"),
                        ("tab:spa-mae-radio", "spa_mae_radio"), ("tab:vitb-compare", "vitb_compare")):
        t = load_table(name)
        for m, g in t.groupby("method", sort=False):
            vc1 = g[g["benchmark"] == "VC-1"]
            w = vc1["suite"].map(VC1_N)
            printed = g.loc[g["suite"] == "Mean S.R.", "value"]
            rows.append(dict(table=label, method=m, printed_mean_sr=float(printed.iloc[0]),
                             from_printed_rows=round(float((vc1["value"] * w).sum() / w.sum()), 2)))
    out = pd.DataFrame(rows)
    out["difference"] = (out["from_printed_rows"] - out["printed_mean_sr"]).round(2)
    return out


def mean_sr_denominators(long: pd.DataFrame, methods=None) -> pd.DataFrame:
    """tab:main-comparison's printed Mean S.R. beside the sum of each method's per-task means
    (OOM = 0): the caption's mean over all tasks, the sum divided by 168 (the convention the
    printed row follows for six methods, see ``data/paper/NOTES.md``) and the denominator each
    printed value implies (sum / printed)."""
    from spa_lite.paper.checks import MAIN_MEAN_SR_DENOMINATOR as D

    tm = M.task_means(long, missing="zero")
    n = tm[["benchmark", "suite", "task"]].drop_duplicates().shape[0]
    total = tm.groupby("method", sort=False)["value"].sum()
    main = load_table("main_comparison")
    printed = main[main["suite"] == "Mean S.R."].set_index("method")["value"]
    methods = list(methods) if methods is not None else [m for m in printed.index if m in total.index]
    out = pd.DataFrame({"printed": printed[methods], "sum of per-task means": total[methods]})
    out[f"sum / {n} (task mean)"] = out["sum of per-task means"] / n
    out[f"sum / {D}"] = out["sum of per-task means"] / D
    out[f"sum / {D}, rounded = printed"] = out[f"sum / {D}"].round(2) == out["printed"]
    out["implied denominator"] = out["sum of per-task means"] / out["printed"]
    return out


def save_report(report: pd.DataFrame, out_dir: str | Path, params: dict | None = None) -> Path:
    """Write ``paper_consistency.csv`` plus ``params.json`` and ``environment.json`` beside it."""
    out_dir = Path(out_dir)
    path = out_dir / "paper_consistency.csv"
    atomic_write_csv(path, report)
    atomic_write_json(out_dir / "params.json", dict(params or {}))
    atomic_write_json(out_dir / "environment.json", environment_info())
    return path


def benchmark_mean_ranks(long: pd.DataFrame, **rank_kw) -> pd.DataFrame:
    """Mean task rank per (benchmark, suite) row × method (Fig. 1a); rows in the frame's order."""
    r = M.task_ranks(long, **rank_kw)
    r["row"] = [f"{b} / {s}" if b != s else b for b, s in zip(r["benchmark"], r["suite"])]
    return r.pivot_table(index="row", columns="method", values="rank", aggfunc="mean", sort=False)


def radar_values(table: pd.DataFrame, focus: str = "SPA", extra=(), higher_is_better: bool = True
                 ) -> pd.DataFrame:
    """Columns for the paper's radar: ``focus``, the best and second-best of the *other*
    methods on each row (an envelope, as in Fig. 1), and any ``extra`` methods."""
    if focus not in table.columns:
        raise ValueError(f"focus={focus!r} not in methods {list(table.columns)}")
    others = table.drop(columns=[focus])
    srt = others.apply(lambda r: r.dropna().sort_values(ascending=not higher_is_better).to_numpy(), axis=1)
    out = pd.DataFrame({focus: table[focus],
                        "best other": [v[0] if len(v) else float("nan") for v in srt],
                        "second-best other": [v[1] if len(v) > 1 else float("nan") for v in srt]},
                       index=table.index)
    for m in extra:
        if m not in table.columns:
            raise ValueError(f"extra method {m!r} not in methods {list(table.columns)}")
        out[m] = table[m]
    return out


def split_methods(text: str, allowed) -> list[str]:
    """Parse a notebook parameter such as ``"MAE, VC-1"`` into method names, checked."""
    allowed = list(allowed)
    out = [m.strip() for m in str(text).split(",") if m.strip()]
    bad = [m for m in out if m not in allowed]
    if bad:
        raise ValueError(f"methods={bad} not allowed; choose from {allowed}")
    return out
