"""Radar chart of per-benchmark success rates (the paper's Fig. 1, top)."""
from __future__ import annotations

from typing import Literal

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from spa_lite.utils.validate import check_choice


def radar_chart(values: pd.DataFrame, methods=None, normalize: Literal["none", "max"] = "none",
                title: str | None = None, ax=None, unit: str = "success rate (%)",
                rmax: float | None = None):
    """One closed polygon per method over the benchmarks (rows of ``values``).

    values: DataFrame, index = benchmark labels (the spokes), columns = methods, entries in
    ``unit``; NaN (e.g. OOM) is drawn at the centre and marked in the spoke label.
    normalize: "none" plots the values on a common radial axis; "max" divides each spoke by
    its largest value among the plotted methods (1 = the best on that benchmark), which makes
    benchmarks of very different difficulty comparable, as in the paper's figure.
    rmax: outer radius (default: 100 for "%" units, else 1.05 × the largest value).
    Returns the figure.
    """
    check_choice("normalize", normalize, ("none", "max"))
    if not isinstance(values, pd.DataFrame) or values.empty:
        raise ValueError("values must be a non-empty DataFrame (benchmarks × methods)")
    methods = list(values.columns) if methods is None else list(methods)
    missing = [m for m in methods if m not in values.columns]
    if missing:
        raise ValueError(f"methods={missing} not in values; available: {list(values.columns)}")
    v = values[methods].astype(float)
    if normalize == "max":
        v = v.div(v.max(axis=1), axis=0)
    n = len(v.index)
    if n < 3:
        raise ValueError(f"a radar chart needs at least 3 benchmarks, got {n}")
    if ax is None:
        fig = plt.figure(figsize=(6.5, 6.5))
        ax = fig.add_subplot(111, projection="polar")
    fig = ax.figure
    angles = np.linspace(0, 2 * np.pi, n, endpoint=False)
    closed = np.concatenate([angles, angles[:1]])
    for m in methods:
        r = v[m].fillna(0.0).to_numpy()
        ax.plot(closed, np.concatenate([r, r[:1]]), lw=2.2 if "SPA" in m else 1.3, label=m)
        ax.fill(closed, np.concatenate([r, r[:1]]), alpha=0.06)
    labels = [f"{b}\n(n/a: {', '.join(m for m in methods if np.isnan(values.loc[b, m]))})"
              if values.loc[b, methods].isna().any() else str(b) for b in v.index]
    ax.set_xticks(angles)
    ax.set_xticklabels(labels, fontsize=8)
    if rmax is None:
        top = float(np.nanmax(v.to_numpy())) * 1.05
        rmax = 1.05 if normalize == "max" else (max(100.0, top) if "%" in unit else top)
    ax.set_ylim(0, rmax)
    radial = unit if normalize == "none" else f"{unit} / best on that benchmark"
    ax.legend(loc="lower left", bbox_to_anchor=(0.92, -0.1), fontsize=8)
    ax.set_title(f"{title}\nradius: {radial}" if title else f"radius: {radial}", pad=22, fontsize=10)
    return fig
