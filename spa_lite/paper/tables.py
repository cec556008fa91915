"""Load the paper's tables (``data/paper/*.csv``, written by :mod:`spa_lite.paper.extract`).

``load_table("appx_mw")`` returns one table; :func:`per_task_results` stacks the per-task
appendix tables behind tab:main-comparison into one long frame (268 tasks, 10 methods).
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from spa_lite.utils.validate import check_choice
from spa_lite.utils.paths import REPO_ROOT

PAPER_DIR = REPO_ROOT / "data" / "paper"
TABLE_NAMES = ("main_comparison", "vitb_compare", "vitb_compare_attributes", "dataset_ablation",
               "mr_loss", "camera_pose", "spa_mae_radio", "real_world", "abl_neural_rendering",
               "appx_rl", "grasp_accuracy", "dataset_summary", "appx_vc1", "appx_fk", "appx_mw",
               "appx_rlbench", "appx_libero", "appx_libero90", "text_claims")
PER_TASK_TABLES = ("appx_vc1", "appx_rlbench", "appx_mw", "appx_libero", "appx_libero90", "appx_fk")
_STR = ("benchmark", "suite", "task", "method", "view", "value_raw", "scale", "note", "mark",
        "status", "metric", "attribute", "claim", "source", "statement")
# Methods of tab:main-comparison, in the paper's column order.
MAIN_METHODS = ("MoCoV3", "MAE", "DINOV2", "CLIP", "EVA", "InternViT-300M", "InternViT-6B",
                "MVP", "VC-1", "SPA")
# (benchmark, suite) rows of tab:main-comparison, in the paper's order.
MAIN_BENCHMARKS = (("VC-1", "AD"), ("VC-1", "MW"), ("VC-1", "DMC"), ("VC-1", "TF"),
                   ("RLBench", "Group 1"), ("RLBench", "Group 2"), ("Meta-World", "Meta-World"),
                   ("LIBERO", "Object"), ("LIBERO", "Spatial"), ("LIBERO", "Goal"),
                   ("LIBERO", "10"), ("LIBERO", "90"), ("Franka-Kitchen", "Franka-Kitchen"))
VITB_METHODS = ("DINOV2-B", "MAE-B", "R3M-B", "VC-1-B", "STP-B", "Voltron-B", "Theia-B", "SPA-B")


def load_table(name: str, paper_dir: str | Path = PAPER_DIR) -> pd.DataFrame:
    """One table by name (see :data:`TABLE_NAMES`); text columns are read as strings."""
    check_choice("name", name, TABLE_NAMES)
    path = Path(paper_dir) / f"{name}.csv"
    df = pd.read_csv(path, dtype={c: "string" for c in _STR}, keep_default_na=True)
    for c in _STR:
        if c in df:
            df[c] = df[c].astype(object).where(df[c].notna(), None)
    if "seed" in df:
        df["seed"] = df["seed"].astype("Int64")
    if "n_tasks" in df:
        df["n_tasks"] = df["n_tasks"].astype("Int64")
    return df


def per_task_results(methods=MAIN_METHODS, paper_dir: str | Path = PAPER_DIR,
                     oom_rows: bool = True) -> pd.DataFrame:
    """The per-task, per-seed results behind tab:main-comparison, in long format.

    ``oom_rows``: add rows with ``value`` NaN and ``note='OOM'`` for the (method, benchmark)
    pairs the main table marks OOM (InternViT-6B on RLBench, Meta-World and Franka Kitchen,
    which have no per-task columns), so every method has all 268 tasks and metrics can
    decide how to treat them (``missing=`` parameters).
    """
    frames = [load_table(n, paper_dir) for n in PER_TASK_TABLES]
    df = pd.concat(frames, ignore_index=True)
    df = df[df["method"].isin(list(methods))].reset_index(drop=True)
    if oom_rows:
        main = load_table("main_comparison", paper_dir)
        oom = main[(main["status"] == "OOM") & main["method"].isin(list(methods))]
        add = []
        for _, r in oom.iterrows():
            tasks = df[(df["benchmark"] == r["benchmark"]) & (df["suite"] == r["suite"])]
            keys = tasks[["benchmark", "suite", "task", "view"]].drop_duplicates()
            seeds = tasks["seed"].drop_duplicates()
            for _, k in keys.iterrows():
                for s in seeds:
                    add.append(dict(k, method=r["method"], seed=s, value=float("nan"),
                                    value_raw="OOM", scale=None, note="OOM"))
        if add:
            df = pd.concat([df, pd.DataFrame(add)], ignore_index=True)
            df["seed"] = df["seed"].astype("Int64")
    return df
