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


def find_probe_results(probe_results) -> dict[str, Path]:
    """Method name → probe ``result.json`` from a dict {method: path} or a list of paths
    (``result.json`` files or folders searched recursively, e.g. notebook 02's ``out_dir``);
    names come from each result's ``encoder`` spec via :func:`runner.method_name`."""
    from spa_lite.embodied.runner import method_name

    if isinstance(probe_results, dict):
        return {str(k): Path(v) for k, v in probe_results.items()}
    if not isinstance(probe_results, (list, tuple)):
        raise ValueError(f"probe_results={probe_results!r} must be a dict {{method: result.json}} or a list of paths")
    found: dict[str, Path] = {}
    for item in probe_results:
        p = Path(item)
        if not p.exists():
            raise ValueError(f"probe_results entry {str(p)!r} does not exist")
        for f in [p] if p.is_file() else sorted(p.rglob("result.json")):
            enc = read_json(f).get("encoder")
            if enc is not None:
                found[method_name(enc)] = f
    return found


def pose_vs_success(df: pd.DataFrame, probe_results, ax=None):
    """Our Fig. 6: mean success (%) against pose-probe translation error, one point per method.

    ``probe_results``: see :func:`find_probe_results`. Returns ``(fig, stats)`` from
    ``spa_lite.plots.correlation_plot`` (Pearson and Spearman with p-values).
    """
    from spa_lite.plots import correlation_plot

    found = find_probe_results(probe_results)
    means = df.groupby(["method", "seed"])["value"].mean().groupby("method").mean()
    names = [n for n in found if n in means.index]
    if len(names) < 3:
        raise ValueError(f"probe results match {names} of the embodied methods {sorted(means.index)}; "
                         f"a correlation needs at least 3")
    err = [read_json(found[n])["translation_error"]["mean"] for n in names]
    return correlation_plot(err, [means[n] for n in names], names, xlabel="pose-probe translation error (m)",
                            ylabel="Meta-World mean success rate (%)", title="Success vs camera-pose error", ax=ax)


__all__ = ["success_bar_chart", "find_probe_results", "pose_vs_success"]
