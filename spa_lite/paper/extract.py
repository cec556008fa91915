"""Extract the SPA paper's result tables from its LaTeX into tidy CSVs under ``data/paper/``.

Run ``python -m spa_lite.paper.extract [--tex data/paper/source/tables.tex] [--out data/paper]``.
The committed CSVs are the output of this script; ``tests/test_paper_data.py`` re-runs it
and checks that it reproduces them. Interpretation rules (scales, malformed numbers) are
applied here and documented in ``data/paper/NOTES.md``; the raw cell is always kept.

Per-task tables use the long format of the contract: ``benchmark, suite, task, method,
seed, view, value, value_raw, scale, note`` with value a success rate in percent.
Aggregate tables use ``benchmark, suite, n_tasks, method, value, std, mark, status,
value_raw`` (mark = best / second / none from ``\\textbf`` / ``\\underline``).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from spa_lite.paper.latex import Cell, clean, parse_cell, rows, table_body
from spa_lite.utils.io import atomic_write_csv
from spa_lite.utils.paths import REPO_ROOT

DEFAULT_TEX = REPO_ROOT / "data" / "paper" / "source" / "tables.tex"

# Printed method labels → one canonical name per model (NOTES.md, "Method names").
CANONICAL = {
    "InternViT300M": "InternViT-300M", "InternViT 300M": "InternViT-300M",
    "InternViT6B": "InternViT-6B", "SPA (Ours)": "SPA", "SPA(Ours)": "SPA", "SPA-L": "SPA",
    "DINOv2": "DINOV2", "SPA-B (Ours)": "SPA-B", "DINOV2-B": "DINOV2-B",
}
MAIN_METHODS = ["MoCoV3", "MAE", "DINOV2", "CLIP", "EVA", "InternViT-300M", "InternViT-6B",
                "MVP", "VC-1", "SPA"]
AGG_COLUMNS = ["benchmark", "suite", "n_tasks", "method", "value", "std", "mark", "status",
               "value_raw", "note"]
LONG_COLUMNS = ["benchmark", "suite", "task", "method", "seed", "view", "value", "value_raw",
                "scale", "note"]


def canon(name: str) -> str:
    name = clean(name)
    return CANONICAL.get(name, name)


def _note(cell: Cell) -> str:
    notes = []
    if cell.status == "malformed":
        notes.append(f"malformed number {cell.text!r} read as {cell.repaired!r}")
    if cell.mark != "none" and not cell.raw.rstrip().endswith("}"):
        notes.append("mark brace closes inside the number")
    return "; ".join(notes)


def _agg_row(benchmark, suite, n_tasks, method, cell: Cell, note: str = "") -> dict:
    n = "; ".join(x for x in (_note(cell), note) if x)
    return dict(benchmark=benchmark, suite=suite, n_tasks=n_tasks, method=method, value=cell.mean,
                std=cell.std, mark=cell.mark, status=cell.status, value_raw=cell.text, note=n)


def _suite_label(text: str) -> tuple[str, int | None]:
    """``'AD (2)'`` → ``('AD', 2)``."""
    text = clean(text)
    if text.endswith(")") and "(" in text:
        name, n = text[:-1].rsplit("(", 1)
        return name.strip(), int(n)
    return text, None


# --------------------------------------------------------------------------- aggregates
def main_comparison(tex: str) -> pd.DataFrame:
    """tab:main-comparison: 13 benchmark rows × 10 methods, then Mean S.R. and Mean Rank."""
    rs = rows(table_body(tex, "tab:main-comparison"))
    out, bench = [], None
    for r in rs[2:]:
        first = clean(r[0])
        if len(r) == 12:  # a multirow group: benchmark, suite, 10 values
            bench = first or bench
            suite, n = _suite_label(r[1])
            vals = r[2:]
        else:  # \multicolumn{2}: one label for benchmark and suite
            label, n = _suite_label(r[0])
            vals = r[1:]
            if label.startswith("Mean"):
                bench, suite = "Overall", label.replace("S.R.", "S.R.").strip()
            else:
                bench = suite = label
        if len(vals) != len(MAIN_METHODS):
            raise ValueError(f"tab:main-comparison row {first!r}: {len(vals)} values")
        for m, c in zip(MAIN_METHODS, vals):
            out.append(_agg_row(bench, suite, n, m, parse_cell(c)))
    return pd.DataFrame(out, columns=AGG_COLUMNS)


def _vc1_block_table(tex: str, label: str, header_row: int) -> pd.DataFrame:
    """Tables with rows VC-1 × {AD, MW, DMC, TF} then Mean S.R. (vitb-compare, spa-mae-radio)."""
    rs = rows(table_body(tex, label))
    methods = [canon(c) for c in rs[header_row][1:]]
    n_tasks = {"AD": 2, "MW": 5, "DMC": 5, "TF": 2}
    out = []
    for r in rs[header_row + 1:]:
        if len(r) == len(methods) + 2:
            suite = clean(r[1])
            vals = r[2:]
            bench, n = "VC-1", n_tasks.get(suite)
        else:
            label_ = clean(r[0])
            if not label_.startswith("Mean"):
                continue  # attribute rows (Is Vanilla?, Embodied?) → separate file
            bench, suite, n, vals = "Overall", "Mean S.R.", 14, r[1:]
        for m, c in zip(methods, vals):
            out.append(_agg_row(bench, suite, n, m, parse_cell(c)))
    return pd.DataFrame(out, columns=AGG_COLUMNS)


def vitb_compare(tex: str) -> pd.DataFrame:
    return _vc1_block_table(tex, "tab:vitb-compare", 0)


def vitb_attributes(tex: str) -> pd.DataFrame:
    rs = rows(table_body(tex, "tab:vitb-compare"))
    methods = [canon(c) for c in rs[0][1:]]
    out = []
    for r in rs[1:3]:
        for m, c in zip(methods, r[1:]):
            out.append(dict(method=m, attribute=clean(r[0]), value=_check(c)))
    return pd.DataFrame(out)


def spa_mae_radio(tex: str) -> pd.DataFrame:
    return _vc1_block_table(tex, "tab:spa-mae-radio", 0)


def _check(c: str) -> str:
    t = clean(c)
    return {"\\cmark": "yes", "\\xmark": "no"}.get(t, t)


def dataset_ablation(tex: str) -> pd.DataFrame:
    rs = rows(table_body(tex, "tab:dataset-ablation"))
    suites = [clean(c) for c in rs[0][1:5]]
    out = []
    for r in rs[1:]:
        m = clean(r[0])
        for s, c in zip(suites, r[1:5]):
            out.append(_agg_row("VC-1", s, {"AD": 2, "MW": 5, "DMC": 5, "TF": 2}[s], m, parse_cell(c)))
        out.append(_agg_row("Overall", "Mean S.R.", 14, m, parse_cell(r[5])))
    return pd.DataFrame(out, columns=AGG_COLUMNS)


def mr_loss(tex: str) -> pd.DataFrame:
    """tab:mr_loss; ``method`` is e.g. ``mr0.50-CDS`` (letters: losses switched on)."""
    rs = rows(table_body(tex, "tab:mr_loss"))
    suites = ["AD", "MW", "DMC", "TF"]
    out = []
    for r in rs[2:]:
        mr = clean(r[0])
        on = [_check(c) == "yes" for c in r[1:4]]
        m = f"mr{mr}-" + "".join(k for k, o in zip("CDS", on) if o)
        extra = dict(mask_ratio=float(mr), color_loss=on[0], depth_loss=on[1], semantic_loss=on[2])
        for s, c in zip(suites, r[4:8]):
            out.append({**_agg_row("VC-1", s, {"AD": 2, "MW": 5, "DMC": 5, "TF": 2}[s], m, parse_cell(c)), **extra})
        out.append({**_agg_row("Overall", "Mean S.R.", 14, m, parse_cell(r[8])), **extra})
    return pd.DataFrame(out)


def camera_pose(tex: str) -> pd.DataFrame:
    rs = rows(table_body(tex, "tab:camera-pose"))
    methods = [canon(c) for c in rs[0][1:]]
    out = []
    for r, metric, scale in ((rs[1], "translation", 1e-2), (rs[2], "rotation_rad", 1e-1)):
        for m, c in zip(methods, r[1:]):
            cell = parse_cell(c)
            out.append(dict(metric=metric, method=m, value=cell.mean, std=cell.std, unit_scale=scale,
                            value_si=cell.mean * scale, std_si=cell.std * scale, mark=cell.mark,
                            value_raw=cell.text))
    return pd.DataFrame(out)


def real_world(tex: str) -> pd.DataFrame:
    rs = rows(table_body(tex, "tab:real-world"))
    methods = [canon(c) for c in rs[0][1:]]
    out = []
    for r in rs[1:]:
        task = clean(r[0])
        bench, suite = ("Overall", "Mean S.R.") if task.startswith("Mean") else ("Real-World", task)
        for m, c in zip(methods, r[1:]):
            out.append(_agg_row(bench, suite, 3 if bench == "Overall" else 1, m, parse_cell(c)))
    return pd.DataFrame(out, columns=AGG_COLUMNS)


def abl_neural_rendering(tex: str) -> pd.DataFrame:
    rs = rows(table_body(tex, "tab:abl-neural-rendering"))
    suites = {"Meta-World": "MW", "DMControl": "DMC"}
    heads = [clean(c) for c in rs[0][1:]]
    out = []
    for r in rs[1:]:
        for h, c in zip(heads, r[1:]):
            out.append(_agg_row("VC-1", suites[h], 5, canon(r[0]), parse_cell(c)))
    return pd.DataFrame(out, columns=AGG_COLUMNS)


def appx_rl(tex: str) -> pd.DataFrame:
    """tab:appx-rl (ViT-B, DrQ-v2): success rate on a 0–1 scale and episode reward."""
    rs = rows(table_body(tex, "tab:appx-rl"))
    out, task = [], None
    for r in rs[1:]:
        task = clean(r[0]) or task
        for metric, c in (("success_rate", r[2]), ("episode_reward", r[3])):
            cell = parse_cell(c)
            out.append(dict(benchmark="Meta-World RL", task=task, method=canon(r[1]), metric=metric,
                            value=cell.mean, mark=cell.mark, value_raw=cell.text))
    return pd.DataFrame(out)


def grasp(tex: str) -> pd.DataFrame:
    rs = rows(table_body(tex, "tab:overall-grasp-accuracy"))
    methods = [canon(c) for c in rs[0][1:]]
    out = []
    for m, c in zip(methods, rs[1][1:]):
        cell = parse_cell(c)
        out.append(dict(benchmark="GraspNet-1Billion", metric="overall top-k accuracy", method=m,
                        value=cell.mean, mark=cell.mark, value_raw=cell.text))
    return pd.DataFrame(out)


def dataset_summary(tex: str) -> pd.DataFrame:
    rs = rows(table_body(tex, "tab:dataset-summary"))
    groups = ["Vision-Centric"] * 3 + ["Multi-Modal"] * 4 + ["Embodied-Specific"] * 3 + ["Distilled"]
    methods = [canon(c) for c in rs[1][1:]] + ["AM-RADIO"]
    methods = [m for m in methods if m]
    out = [dict(method=m, attribute="category", value=g) for m, g in zip(methods, groups)]
    for r in rs[2:]:
        for m, c in zip(methods, r[1:]):
            out.append(dict(method=m, attribute=clean(r[0]), value=_check(c)))
    return pd.DataFrame(out)


# --------------------------------------------------------------------------- per task
VC1_SUITES = ["AD"] * 2 + ["MW"] * 5 + ["DMC"] * 5 + ["TF"] * 2


def _long(benchmark, suite, task, method, seed, cell: Cell, scale: str, factor: float,
          view=None, note: str = "") -> dict:
    value = None if cell.mean is None else round(cell.mean * factor, 6)
    n = "; ".join(x for x in (_note(cell), note) if x)
    return dict(benchmark=benchmark, suite=suite, task=task, method=method, seed=seed, view=view,
                value=value, value_raw=cell.text, scale=scale, note=n)


def appx_vc1(tex: str) -> pd.DataFrame:
    """tab:appx-vc1. DMC blocks printed on the 0–1000 return scale are divided by 10."""
    rs = rows(table_body(tex, "tab:appx-vc1"))
    tasks = [clean(c) for c in rs[1][2:]]
    out, method = [], None
    for r in rs[2:]:
        if len(r) == 1:
            continue  # "ViT-L Methods" / "ViT-B Methods and Others" separators
        method = canon(r[0]) if clean(r[0]) else method
        seed = int(clean(r[1]))
        cells = [parse_cell(c) for c in r[2:]]
        dmc = [c for s, c in zip(VC1_SUITES, cells) if s == "DMC"]
        thousand = any(c.mean is not None and c.mean > 100 for c in dmc)
        for s, t, c in zip(VC1_SUITES, tasks, cells):
            if s == "DMC" and thousand:
                note = ""
                if c.mean is not None and c.mean < 100:
                    note = "value <100 inside a 0-1000 block: read as already divided by 10 (NOTES.md)"
                    out.append(_long("VC-1", s, t, method, seed, c, "0-100", 1.0, note=note))
                else:
                    out.append(_long("VC-1", s, t, method, seed, c, "0-1000", 0.1))
            else:
                out.append(_long("VC-1", s, t, method, seed, c, "0-100", 1.0))
    return pd.DataFrame(out, columns=LONG_COLUMNS)


def appx_fk(tex: str) -> pd.DataFrame:
    rs = rows(table_body(tex, "tab:appx-fk"))
    methods = [canon(c) for c in rs[0][3:]]
    out, task, view = [], None, None
    for r in rs[1:]:
        task = clean(r[0]) or task
        view = clean(r[1]) or view
        seed = int(clean(r[2]))
        for m, c in zip(methods, r[3:]):
            out.append(_long("Franka-Kitchen", "Franka-Kitchen", task, m, seed, parse_cell(c),
                             "0-100", 1.0, view=view))
    return pd.DataFrame(out, columns=LONG_COLUMNS)


def _method_seed_columns(header: list[str], seeds: list[str]) -> list[tuple[str, int]]:
    methods = [canon(c) for c in header if clean(c) and clean(c) != "Method"]
    seeds = [int(clean(s)) for s in seeds]
    if len(seeds) != 3 * len(methods):
        raise ValueError(f"{len(methods)} methods but {len(seeds)} seed columns")
    return [(m, s) for m, s in zip([m for m in methods for _ in range(3)], seeds)]


def appx_mw(tex: str) -> pd.DataFrame:
    rs = rows(table_body(tex, "tab:appx-mw"))
    cols = _method_seed_columns(rs[0][1:], rs[1][1:])
    out = []
    for r in rs[2:]:
        task = clean(r[0])
        for (m, s), c in zip(cols, r[1:]):
            out.append(_long("Meta-World", "Meta-World", task, m, s, parse_cell(c), "0-100", 1.0))
    return pd.DataFrame(out, columns=LONG_COLUMNS)


def appx_rlbench(tex: str) -> pd.DataFrame:
    """tab:appx-rlbench: one run per task (fixed train/test split), so ``seed`` is empty."""
    rs = rows(table_body(tex, "tab:appx-rlbench"))
    methods = [canon(c) for c in rs[0][1:]]
    out, group = [], None
    for r in rs[1:]:
        first = clean(r[0])
        if first.startswith("Group"):
            group = first
            continue
        for m, c in zip(methods, r[1:]):
            out.append(_long("RLBench", group, first, m, None, parse_cell(c), "0-100", 1.0))
    return pd.DataFrame(out, columns=LONG_COLUMNS)


def _libero(tex: str, label: str) -> pd.DataFrame:
    rs = rows(table_body(tex, label))
    cols = _method_seed_columns(rs[0][1:], rs[1][1:])
    out, suite = [], None
    for r in rs[2:]:
        first = clean(r[0])
        if len(r) == 1:
            suite = first.replace("LIBERO-", "").capitalize()
            continue
        for (m, s), c in zip(cols, r[1:]):
            out.append(_long("LIBERO", suite, first, m, s, parse_cell(c), "0-1", 100.0))
    return pd.DataFrame(out, columns=LONG_COLUMNS)


def appx_libero(tex: str) -> pd.DataFrame:
    return _libero(tex, "tab:appx-libero")


def appx_libero90(tex: str) -> pd.DataFrame:
    return _libero(tex, "tab:appx-libero90")


# file name → (extractor, source label)
TABLES = {
    "main_comparison.csv": (main_comparison, "tab:main-comparison"),
    "vitb_compare.csv": (vitb_compare, "tab:vitb-compare"),
    "vitb_compare_attributes.csv": (vitb_attributes, "tab:vitb-compare"),
    "dataset_ablation.csv": (dataset_ablation, "tab:dataset-ablation"),
    "mr_loss.csv": (mr_loss, "tab:mr_loss"),
    "camera_pose.csv": (camera_pose, "tab:camera-pose"),
    "spa_mae_radio.csv": (spa_mae_radio, "tab:spa-mae-radio"),
    "real_world.csv": (real_world, "tab:real-world"),
    "abl_neural_rendering.csv": (abl_neural_rendering, "tab:abl-neural-rendering"),
    "appx_rl.csv": (appx_rl, "tab:appx-rl"),
    "grasp_accuracy.csv": (grasp, "tab:overall-grasp-accuracy"),
    "dataset_summary.csv": (dataset_summary, "tab:dataset-summary"),
    "appx_vc1.csv": (appx_vc1, "tab:appx-vc1"),
    "appx_fk.csv": (appx_fk, "tab:appx-fk"),
    "appx_mw.csv": (appx_mw, "tab:appx-mw"),
    "appx_rlbench.csv": (appx_rlbench, "tab:appx-rlbench"),
    "appx_libero.csv": (appx_libero, "tab:appx-libero"),
    "appx_libero90.csv": (appx_libero90, "tab:appx-libero90"),
}


def extract_all(tex_path: str | Path = DEFAULT_TEX) -> dict[str, pd.DataFrame]:
    """Every table of :data:`TABLES` as a DataFrame, keyed by CSV file name."""
    tex_path = Path(tex_path)
    if not tex_path.is_file():
        raise ValueError(f"tex={str(tex_path)!r} is not a file; pass the paper's LaTeX source "
                         f"or data/paper/source/tables.tex")
    try:
        tex = tex_path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"tex={str(tex_path)!r} is not a text file (not UTF-8); pass the paper's LaTeX source "
                         f"or data/paper/source/tables.tex") from None
    return {name: fn(tex) for name, (fn, _) in TABLES.items()}


@dataclass
class ExtractArgs:
    """Extract the paper's tables from its LaTeX source into long-format CSVs."""

    tex: str = str(DEFAULT_TEX)
    """LaTeX source (the paper's, or data/paper/source/tables.tex)"""
    out: str = str(DEFAULT_TEX.parents[1])
    """output folder"""


def main(argv: list[str] | None = None) -> int:
    import sys

    from spa_lite.utils.tyro_cli import parse_cli
    from spa_lite.utils.validate import check_out_dir

    a, code = parse_cli(ExtractArgs, argv, prog="spa-lite paper-extract", description=__doc__.splitlines()[0])
    if a is None:
        return code
    try:
        check_out_dir("out", a.out)
        tables = extract_all(a.tex)  # every table parsed before the first is written
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for name, df in tables.items():
        atomic_write_csv(Path(a.out) / name, df)
        print(f"{name}: {len(df)} rows")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
