"""Scatter with a fitted line and Pearson / Spearman statistics (the paper's Fig. 6).

:func:`correlation_plot` draws one point per method; given ``xerr`` / ``yerr`` each point gets
its error bars (symmetric, or asymmetric ``[2, n]`` for bootstrap intervals), and given
``n_boot`` the legend carries a bootstrap interval of each coefficient
(:func:`correlation_interval`: methods resampled with replacement — the interval says how much
the coefficient depends on *which* methods were measured; it does not propagate each point's own
error bars). The fitted line is drawn by seaborn's ``regplot``; with ``n_boot`` it carries the
line's bootstrap band at the same level.
"""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import seaborn as sns

from spa_lite.paper.metrics import correlation
from spa_lite.stats import Interval
from spa_lite.utils.validate import check_choice, check_range

METHODS = ("pearson", "spearman")


def _coefficient(x: np.ndarray, y: np.ndarray, method: str) -> np.ndarray:
    """Row-wise Pearson (or Spearman: Pearson of ranks) of x, y [B, n]; NaN where one is constant."""
    if method == "spearman":
        from scipy.stats import rankdata

        x, y = rankdata(x, axis=1), rankdata(y, axis=1)
    xc = x - x.mean(axis=1, keepdims=True)
    yc = y - y.mean(axis=1, keepdims=True)
    den = np.sqrt((xc * xc).sum(axis=1) * (yc * yc).sum(axis=1))
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (xc * yc).sum(axis=1) / den
    r[den <= 1e-12] = np.nan
    return r


def correlation_interval(x, y, method: str = "pearson", n_boot: int = 2000, level: float = 0.95,
                         seed: int = 0) -> Interval:
    """A percentile bootstrap interval of Pearson r or Spearman ρ, resampling the points (methods).

    Resamples in which x or y is constant (no coefficient) are dropped; ``n_boot`` in the result
    is the number kept. Deterministic for a ``seed``.
    """
    check_choice("method", method, METHODS)
    check_range("n_boot", n_boot, 1, integer=True)
    check_range("level", level, 0.0, 1.0, lo_inclusive=False, hi_inclusive=False)
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"x and y must be 1-D of equal length, got shapes {x.shape} and {y.shape}")
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if x.size < 3:
        raise ValueError(f"need at least 3 finite points for a correlation interval, got n={x.size}")
    est = float(_coefficient(x[None], y[None], method)[0])
    idx = np.random.default_rng(seed).integers(0, x.size, size=(n_boot, x.size))
    reps = _coefficient(x[idx], y[idx], method)
    reps = reps[np.isfinite(reps)]
    if reps.size == 0:
        raise ValueError("every bootstrap resample had a constant x or y; the correlation has no interval")
    a = (1.0 - level) / 2.0
    lo, hi = np.quantile(reps, [a, 1.0 - a])
    return Interval(est, float(lo), float(hi), level, int(x.size), int(reps.size))


def _err(e, n: int, name: str):
    if e is None:
        return None
    arr = np.asarray(e, dtype=float)
    if arr.shape not in ((n,), (2, n)):
        raise ValueError(f"{name} has shape {arr.shape}; give ({n},) for symmetric or (2, {n}) for "
                         f"(below, above) error bars")
    if np.any(arr[np.isfinite(arr)] < 0):
        raise ValueError(f"{name} holds negative lengths; error bars are distances from the point")
    return arr


def correlation_plot(x, y, labels, xlabel: str, ylabel: str, title: str | None = None, ax=None,
                     xerr=None, yerr=None, n_boot: int = 0, level: float = 0.95, seed: int = 0):
    """Scatter ``y`` against ``x`` with one labelled point per entry of ``labels``, the
    least-squares line, and Pearson r / Spearman ρ with two-sided p-values in the legend.

    ``xerr`` / ``yerr``: error bar lengths, ``[n]`` or ``[2, n]`` (below / above the point).
    ``n_boot`` > 0 adds ``pearson_ci`` / ``spearman_ci`` (:func:`correlation_interval`, dicts of
    :class:`~spa_lite.stats.Interval`) to the stats and the legend.
    Returns ``(fig, stats)`` with ``stats`` from :func:`spa_lite.paper.metrics.correlation`
    plus ``slope`` and ``intercept`` of the fitted line.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    labels = [str(s) for s in labels]
    if len(labels) != len(x):
        raise ValueError(f"labels has {len(labels)} entries but x has {len(x)}")
    stats = correlation(x, y)  # validates shapes and finiteness
    check_range("n_boot", n_boot, 0, integer=True)
    xe, ye = _err(xerr, len(x), "xerr"), _err(yerr, len(x), "yerr")
    ok = np.isfinite(x) & np.isfinite(y)
    slope, intercept = np.polyfit(x[ok], y[ok], 1)
    stats.update(slope=float(slope), intercept=float(intercept))
    ci_text = {"pearson": "", "spearman": ""}
    if n_boot:
        for m in METHODS:
            try:
                iv = correlation_interval(x, y, m, n_boot=n_boot, level=level, seed=seed)
            except ValueError as e:  # e.g. every encoder at 0 % success: no coefficient, no interval
                stats[f"{m}_ci"], ci_text[m] = None, f", no CI: {e}"
                continue
            stats[f"{m}_ci"] = iv.as_dict()
            ci_text[m] = f", {100 * level:.0f}% CI [{iv.lo:.2f}, {iv.hi:.2f}]"
    if ax is None:
        fig, ax = plt.subplots(figsize=(5.5, 4.2))
    fig = ax.figure
    pick = (lambda e: None if e is None else (e[ok] if e.ndim == 1 else e[:, ok]))
    if xe is not None or ye is not None:
        ax.errorbar(x[ok], y[ok], xerr=pick(xe), yerr=pick(ye), fmt="none", ecolor="0.55", elinewidth=0.9,
                    capsize=2, zorder=2)
    ax.scatter(x[ok], y[ok], s=28, zorder=3, label=f"methods (n={stats['n']})")
    for xi, yi, s, k in zip(x, y, labels, ok):
        if k:
            ax.annotate(s, (xi, yi), textcoords="offset points", xytext=(4, 3), fontsize=7)
    # The least-squares line by seaborn, with its bootstrap band (points resampled) when n_boot > 0.
    sns.regplot(x=x[ok], y=y[ok], ax=ax, scatter=False, truncate=True, ci=100 * level if n_boot else None,
                n_boot=max(n_boot, 1), seed=seed, color="tab:red",
                line_kws=dict(ls="--", lw=1.2), label=(
                    f"fit: Pearson r={stats['pearson_r']:.2f} (p={stats['pearson_p']:.2g}{ci_text['pearson']})\n"
                    f"Spearman ρ={stats['spearman_r']:.2f} (p={stats['spearman_p']:.2g}{ci_text['spearman']})"))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    if title:
        ax.set_title(title)
    return fig, stats


__all__ = ["correlation_plot", "correlation_interval"]
