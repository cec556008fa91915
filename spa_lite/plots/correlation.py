"""Scatter with a fitted line and Pearson / Spearman statistics (the paper's Fig. 6)."""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from spa_lite.paper.metrics import correlation


def correlation_plot(x, y, labels, xlabel: str, ylabel: str, title: str | None = None, ax=None):
    """Scatter ``y`` against ``x`` with one labelled point per entry of ``labels``, the
    least-squares line, and Pearson r / Spearman ρ with two-sided p-values in the legend.

    Returns ``(fig, stats)`` with ``stats`` from :func:`spa_lite.paper.metrics.correlation`
    plus ``slope`` and ``intercept`` of the fitted line.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    labels = [str(s) for s in labels]
    if len(labels) != len(x):
        raise ValueError(f"labels has {len(labels)} entries but x has {len(x)}")
    stats = correlation(x, y)  # validates shapes and finiteness
    ok = np.isfinite(x) & np.isfinite(y)
    slope, intercept = np.polyfit(x[ok], y[ok], 1)
    stats.update(slope=float(slope), intercept=float(intercept))
    if ax is None:
        fig, ax = plt.subplots(figsize=(5.5, 4.2))
    fig = ax.figure
    ax.scatter(x[ok], y[ok], s=28, zorder=3, label=f"methods (n={stats['n']})")
    for xi, yi, s, k in zip(x, y, labels, ok):
        if k:
            ax.annotate(s, (xi, yi), textcoords="offset points", xytext=(4, 3), fontsize=7)
    xs = np.linspace(x[ok].min(), x[ok].max(), 50)
    ax.plot(xs, slope * xs + intercept, "--", lw=1.2, color="tab:red",
            label=(f"fit: Pearson r={stats['pearson_r']:.2f} (p={stats['pearson_p']:.2g})\n"
                   f"Spearman ρ={stats['spearman_r']:.2f} (p={stats['spearman_p']:.2g})"))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    if title:
        ax.set_title(title)
    return fig, stats
