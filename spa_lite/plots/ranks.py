"""Rank-distribution charts (the paper's Fig. 1, bottom): share of tasks at rank 1, 2, 3, ≥4."""
from __future__ import annotations

import math
from typing import Literal

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from spa_lite.utils.validate import check_choice

_COLORS = ("#2b8cbe", "#7bccc4", "#bae4bc", "#d9d9d9", "#969696", "#636363")


def rank_distribution_chart(dist: pd.DataFrame, methods=None, kind: Literal["pie", "bar"] = "pie",
                            ncols: int = 5, title: str | None = None, ax=None):
    """Draw ``dist`` (rows = methods, columns = rank bins, rows summing to 1).

    kind: "pie" — one donut per method (grid of ``ncols`` columns; ``ax`` must be None);
    "bar" — one horizontal stacked bar per method on ``ax`` (share of tasks, %).
    ``dist`` is what :func:`spa_lite.paper.metrics.rank_distribution` returns. Returns the figure.
    """
    check_choice("kind", kind, ("pie", "bar"))
    if not isinstance(dist, pd.DataFrame) or dist.empty:
        raise ValueError("dist must be a non-empty DataFrame (methods × rank bins)")
    methods = list(dist.index) if methods is None else list(methods)
    bad = [m for m in methods if m not in dist.index]
    if bad:
        raise ValueError(f"methods={bad} not in dist; available: {list(dist.index)}")
    sums = dist.loc[methods].sum(axis=1).to_numpy()
    if not np.allclose(sums, 1.0, atol=1e-6):
        raise ValueError(f"each row of dist must sum to 1, got {sums.round(4).tolist()}")
    bins = [str(c) for c in dist.columns]
    colors = _COLORS[: len(bins)]
    if kind == "bar":
        if ax is None:
            fig, ax = plt.subplots(figsize=(7, 0.45 * len(methods) + 1.2))
        fig = ax.figure
        left = np.zeros(len(methods))
        for b, col, c in zip(bins, dist.columns, colors):
            w = 100 * dist.loc[methods, col].to_numpy()
            ax.barh(methods, w, left=left, color=c, label=f"rank {b}")
            left += w
        ax.set_xlabel("share of tasks (%)")
        ax.set_ylabel("method")
        ax.set_xlim(0, 100)
        ax.invert_yaxis()
        ax.legend(ncol=len(bins), loc="lower center", bbox_to_anchor=(0.5, 1.0), fontsize=8)
        if title:
            ax.set_title(title, pad=24)
        return fig
    if ax is not None:
        raise ValueError("kind='pie' draws its own grid of axes; pass ax=None")
    ncols = max(1, min(ncols, len(methods)))
    nrows = math.ceil(len(methods) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(2.2 * ncols, 2.3 * nrows + 0.6))
    axes = np.atleast_1d(axes).ravel()
    for a, m in zip(axes, methods):
        share = dist.loc[m].to_numpy()
        a.pie(share, colors=colors, startangle=90, counterclock=True,
              wedgeprops=dict(width=0.45, edgecolor="white"))
        a.text(0, 0, f"{100 * share[0]:.0f}%", ha="center", va="center", fontsize=9)
        a.set_title(m, fontsize=9)
    for a in axes[len(methods):]:
        a.axis("off")
    handles = [plt.matplotlib.patches.Patch(color=c, label=f"rank {b}") for b, c in zip(bins, colors)]
    fig.legend(handles=handles, loc="lower center", ncol=len(bins), fontsize=8)
    fig.suptitle(title or "share of tasks at each rank (centre: rank 1, %)", fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    return fig
