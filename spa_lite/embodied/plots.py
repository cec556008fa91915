"""Embodied figures: success per task (bar chart) and our Fig. 6 (success vs pose error)."""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from spa_lite.embodied.results import task_means
from spa_lite.utils.io import read_json


def success_bar_chart(df: pd.DataFrame, ax=None, title: str | None = None):
    """Grouped bars: mean success (%) per task and method, error bars = std over seeds."""
    m = task_means(df)
    tasks = [t for t in dict.fromkeys(m["task"]) if t != "mean"] + ["mean"]
    methods = list(dict.fromkeys(m["method"]))
    if ax is None:
        _, ax = plt.subplots(figsize=(1.2 + 1.1 * len(tasks), 3.6))
    w = 0.8 / len(methods)
    for i, meth in enumerate(methods):
        sub = m[m["method"] == meth].set_index("task").reindex(tasks)
        ax.bar(np.arange(len(tasks)) + (i - (len(methods) - 1) / 2) * w, sub["mean"], w, yerr=sub["std"],
               capsize=2, label=f"{meth} (seeds={int(sub['seeds'].max())})")
    ax.set_xticks(np.arange(len(tasks)), tasks, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("success rate (%)")
    ax.set_xlabel("Meta-World task")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=7)
    ax.set_title(title or "Meta-World (VC-1 protocol, lite): success per task")
    ax.grid(axis="y", alpha=0.3)
    return ax.figure


def pose_vs_success(df: pd.DataFrame, probe_results: dict[str, str], ax=None):
    """Our Fig. 6: mean success (%) against pose-probe translation error, one point per method.

    ``probe_results`` maps a method name (as in ``df``) to the ``result.json`` of
    ``python -m spa_lite.probe``. Returns ``(fig, stats)`` from ``spa_lite.plots.correlation_plot``.
    """
    from spa_lite.plots import correlation_plot

    means = df.groupby(["method", "seed"])["value"].mean().groupby("method").mean()
    names = [n for n in probe_results if n in means.index]
    missing = sorted(set(probe_results) - set(names))
    if missing:
        raise ValueError(f"probe_results names {missing} have no embodied results; known: {sorted(means.index)}")
    if len(names) < 3:
        raise ValueError(f"probe_results has {len(names)} methods; a correlation needs at least 3")
    err = [read_json(Path(probe_results[n]))["translation_error"]["mean"] for n in names]
    return correlation_plot(err, [means[n] for n in names], names, xlabel="pose-probe translation error (m)",
                            ylabel="Meta-World mean success rate (%)", title="Success vs camera-pose error", ax=ax)


__all__ = ["success_bar_chart", "pose_vs_success"]
