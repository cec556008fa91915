"""Long-format embodied results (the same columns as ``data/paper/`` per-task tables).

Columns: ``benchmark`` ("metaworld"), ``suite`` ("metaworld-lite": our VC-1-style
Meta-World evaluation at lite scale), ``task`` (short name, e.g. "drawer-open"),
``method`` (encoder name), ``seed`` (training seed), ``value`` (success rate in percent,
0–100), plus ``value_raw`` (successes / episodes), ``scale`` ("percent") and ``note``
(the scoring rule, e.g. "success at final step; last epoch; 10 episodes").
"""
from __future__ import annotations

import pandas as pd

BENCHMARK = "metaworld"
SUITE = "metaworld-lite"
COLUMNS = ["benchmark", "suite", "task", "method", "seed", "value", "value_raw", "scale", "note"]


def result_row(task: str, method: str, seed: int, successes: int, episodes: int, note: str = "") -> dict:
    """One (task, method, seed) row; value = 100 · successes / episodes."""
    if episodes <= 0:
        raise ValueError(f"episodes={episodes} must be positive")
    return {"benchmark": BENCHMARK, "suite": SUITE, "task": task, "method": method, "seed": int(seed),
            "value": 100.0 * successes / episodes, "value_raw": f"{successes}/{episodes}", "scale": "percent",
            "note": note}


def to_frame(rows: list[dict]) -> pd.DataFrame:
    df = pd.DataFrame(rows, columns=COLUMNS)
    return df.sort_values(["method", "task", "seed"], kind="stable").reset_index(drop=True)


def task_means(df: pd.DataFrame) -> pd.DataFrame:
    """Mean ± std over seeds per (method, task), plus each method's mean success rate ("mean")."""
    g = df.groupby(["method", "task"], sort=True)["value"]
    out = pd.DataFrame({"mean": g.mean(), "std": g.std(ddof=0), "seeds": g.count()}).reset_index()
    overall = df.groupby(["method", "seed"])["value"].mean().groupby("method")
    tot = pd.DataFrame({"task": "mean", "mean": overall.mean(), "std": overall.std(ddof=0),
                        "seeds": overall.count()}).reset_index()
    return pd.concat([out, tot], ignore_index=True)


def success_table(df: pd.DataFrame, decimals: int = 1) -> pd.DataFrame:
    """Methods × tasks table of "mean±std" strings (the paper's table layout)."""
    m = task_means(df)
    m["cell"] = [f"{a:.{decimals}f}±{b:.{decimals}f}" for a, b in zip(m["mean"], m["std"])]
    tab = m.pivot(index="method", columns="task", values="cell")
    cols = [c for c in tab.columns if c != "mean"] + ["mean"]
    return tab[cols]


__all__ = ["BENCHMARK", "SUITE", "COLUMNS", "result_row", "to_frame", "task_means", "success_table"]
