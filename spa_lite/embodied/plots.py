"""Embodied figures: success per task with intervals and the ceiling, success against image size,
and our Fig. 6 (success against camera-pose error, both with intervals)."""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from spa_lite.embodied.results import task_means
from spa_lite.utils.io import read_json
from spa_lite.utils.validate import check_choice

POSE_METRICS = {"translation_error": "pose-probe translation error (normalised units)",
                "rotation_error_deg": "pose-probe rotation error (deg)"}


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


def interval_bar_chart(summary: dict, ax=None, title: str | None = None, xlabel: str = "Meta-World task"):
    """Bars of each pixel method's success (%) per task and over tasks with 95 % two-level
    bootstrap intervals; the state ceiling as a black tick (with its interval) over each group."""
    methods, ceiling = summary["pixel_methods"], summary.get("ceiling")
    first = summary["methods"][(methods or [ceiling])[0]]
    tasks = list(first["tasks"]) + ["mean"]
    if ax is None:
        _, ax = plt.subplots(figsize=(1.6 + 1.2 * len(tasks), 3.8))
    w = 0.8 / max(1, len(methods))

    def get(m, t):
        d = summary["methods"][m]
        return d["mean"] if t == "mean" else d["tasks"][t]

    xs = np.arange(len(tasks))
    for i, m in enumerate(methods):
        est = np.array([get(m, t)["estimate"] for t in tasks])
        lo = np.array([get(m, t)["lo"] for t in tasks])
        hi = np.array([get(m, t)["hi"] for t in tasks])
        ax.bar(xs + (i - (len(methods) - 1) / 2) * w, est, w, yerr=[est - lo, hi - est], capsize=2, label=m)
    if ceiling:
        est = np.array([get(ceiling, t)["estimate"] for t in tasks])
        lo = np.array([get(ceiling, t)["lo"] for t in tasks])
        hi = np.array([get(ceiling, t)["hi"] for t in tasks])
        ax.errorbar(xs, est, yerr=[est - lo, hi - est], fmt="_", color="k", ms=28, mew=2, capsize=3,
                    label=summary.get("ceiling_label", "state ceiling (privileged state)"))
    ax.set_xticks(xs, tasks, rotation=20, ha="right", fontsize=8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 105)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    eps = first["episodes_per_seed"]
    bench = {"franka-kitchen": "Franka Kitchen (R3M protocol, lite)", "metaworld": "Meta-World with a diffusion policy"
             }.get(summary.get("benchmark"), "Meta-World (VC-1 lite)")
    unit = "task / view" if summary.get("units") == "task/view" else "task"
    ax.set_title(title or f"{bench}, {len(first['seeds'])} seeds x {eps} episodes per {unit}; "
                          f"95 % CI; score: {summary['score_rule']}", fontsize=9)
    return ax.figure


def resolution_chart(summary: dict, ax=None, title: str | None = None):
    """Success (%) over tasks against render size, one line per encoder (dodged sideways so the
    intervals do not overlap), 95 % two-level bootstrap intervals."""
    if ax is None:
        _, ax = plt.subplots(figsize=(5.8, 3.9))
    names = list(summary["curves"])
    for i, enc in enumerate(names):
        by_size = summary["curves"][enc]
        sizes = sorted(int(s) for s in by_size)
        est = np.array([by_size[str(s)]["estimate"] for s in sizes])
        lo = np.array([by_size[str(s)]["lo"] for s in sizes])
        hi = np.array([by_size[str(s)]["hi"] for s in sizes])
        dx = (i - (len(names) - 1) / 2) * 1.5
        ax.errorbar(np.array(sizes) + dx, est, yerr=[est - lo, hi - est], marker="o", capsize=3, label=enc)
    ax.set_xticks(summary["sizes"])
    ax.set_xlabel("rendered image side (px)")
    ax.set_ylabel(f"success rate, {' + '.join(summary['tasks'])} (%)", fontsize=8)
    ax.set_ylim(0, 105)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(title or f"success vs image size: {len(summary['seeds'])} seeds x {summary['episodes']} episodes "
                          f"per task and point, horizon {summary['horizon']}, {summary['demos']} demos\n"
                          f"95 % CI (bootstrap over seeds and episodes); score: {summary['score_rule']}", fontsize=8)
    return ax.figure


def find_probe_results(probe_results, pooling: str = "cls") -> dict[str, Path]:
    """Method name → probe ``result.json`` from a dict {method: path} or a list of paths
    (``result.json`` files or folders searched recursively, e.g. notebook 02's ``out_dir``);
    names come from each result's ``encoder`` via :func:`runner.method_name` (a probe control
    ``control:pixels8`` → ``control-pixels8``, as the embodied control). Only results of
    ``pooling`` (the paper's [CLS] by default) and controls are kept."""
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
            r = read_json(f)
            enc = r.get("encoder")
            if enc is None:
                continue
            params = r.get("params", {})
            if params.get("pooling", "cls") not in (None, pooling):
                continue
            name = method_name(enc)
            if name in found and found[name].resolve() != f.resolve():
                raise ValueError(f"probe_results hold two results for {name!r} ({found[name]} and {f}); pass a "
                                 f"narrower folder or a dict {{method: result.json}}")
            found[name] = f
    return found


def _probe_point(result: dict, metric: str) -> tuple[float, float, float, str]:
    """(estimate, lo, hi, source) of a probe metric: its interval over held-out scenes when the
    result has one, else mean ± std over probe seeds."""
    iv = (result.get("interval") or {}).get(metric)
    if iv is not None:
        src = f"{100 * iv.get('level', 0.95):.0f}% CI over held-out scenes"
        return float(iv["estimate"]), float(iv["lo"]), float(iv["hi"]), src
    m = result.get(metric)
    if m is None:
        raise ValueError(f"metric={metric!r} is not in the probe result (keys: {sorted(result)})")
    return float(m["mean"]), float(m["mean"] - m["std"]), float(m["mean"] + m["std"]), "mean ± std over probe seeds"


def fig6_points(embodied: pd.DataFrame, probe_results, metric: str = "translation_error", n_boot: int = 2000,
                pooling: str = "cls") -> pd.DataFrame:
    """One row per method with both a probe result and embodied results: ``x`` (pose error) with
    ``x_lo``/``x_hi``, ``y`` (mean success over tasks, %) with ``y_lo``/``y_hi`` and where each
    interval comes from.

    ``embodied``: per-episode results (``episodes.csv``: y intervals by the two-level bootstrap
    of :mod:`spa_lite.embodied.stats`) or the long results frame (y = mean ± std over seeds).
    """
    from spa_lite.embodied.stats import success_interval

    check_choice("metric", metric, list(POSE_METRICS))
    found = find_probe_results(probe_results, pooling=pooling)
    per_episode = "episode_seed" in embodied.columns
    names = [n for n in found if n in set(embodied["method"])]
    rows = []
    for n in names:
        x, xlo, xhi, xsrc = _probe_point(read_json(found[n]), metric)
        sub = embodied[embodied["method"] == n]
        if per_episode:
            iv = success_interval(sub, n_boot=n_boot)
            y, ylo, yhi, ysrc = iv.estimate, iv.lo, iv.hi, "95% CI, bootstrap over seeds and episodes"
        else:
            per_seed = sub.groupby("seed")["value"].mean()
            y, s = float(per_seed.mean()), float(per_seed.std(ddof=0))
            ylo, yhi, ysrc = y - s, y + s, "mean ± std over seeds"
        rows.append({"method": n, "x": x, "x_lo": xlo, "x_hi": xhi, "x_source": xsrc,
                     "y": y, "y_lo": ylo, "y_hi": yhi, "y_source": ysrc, "probe_result": str(found[n])})
    return pd.DataFrame(rows, columns=["method", "x", "x_lo", "x_hi", "x_source", "y", "y_lo", "y_hi", "y_source",
                                       "probe_result"])


NUMBERED_ABOVE = 6  # more points than this: numbered markers and a key, so that a cluster stays readable


def pose_vs_success(embodied: pd.DataFrame, probe_results, ax=None, metric: str = "translation_error",
                    n_boot: int = 2000, pooling: str = "cls", numbered: bool | None = None):
    """Our Fig. 6: mean success (%) against a pose-probe error, one point per method with both
    intervals, Pearson and Spearman with p-values and bootstrap intervals (methods resampled).

    ``numbered`` (default: when more than :data:`NUMBERED_ABOVE` points) labels the points 1..n instead of by
    name; ``points["key"]`` holds the numbers. Returns ``(fig, stats, points)``; ``stats`` from
    :func:`spa_lite.plots.correlation_plot`.
    """
    from spa_lite.plots.correlation import correlation_plot

    pts = fig6_points(embodied, probe_results, metric, n_boot=n_boot, pooling=pooling)
    if len(pts) < 3:
        raise ValueError(f"probe results match {list(pts['method'])} of the embodied methods "
                         f"{sorted(set(embodied['method']))}; a correlation needs at least 3")
    xerr = np.stack([pts["x"] - pts["x_lo"], pts["x_hi"] - pts["x"]])
    yerr = np.stack([pts["y"] - pts["y_lo"], pts["y_hi"] - pts["y"]])
    src = f"x: {pts['x_source'].iloc[0]}; y: {pts['y_source'].iloc[0]}"
    numbered = len(pts) > NUMBERED_ABOVE if numbered is None else numbered
    pts = pts.assign(key=[str(i + 1) for i in range(len(pts))] if numbered else list(pts["method"]))
    fig, stats = correlation_plot(pts["x"], pts["y"], pts["key"], xlabel=POSE_METRICS[metric],
                                  ylabel="Meta-World mean success rate (%)", ax=ax, xerr=xerr, yerr=yerr,
                                  n_boot=n_boot, title=f"Success vs camera-pose error (n={len(pts)})\n{src}")
    axis = fig.axes[0] if ax is None else ax
    axis.title.set_fontsize(8)
    axis.set_ylim(-5, 105)  # a success rate is a percentage: the fit's band beyond [0, 100] is not data
    return fig, stats, pts


def pose_vs_success_figure(embodied: pd.DataFrame, probe_results, metrics=tuple(POSE_METRICS), n_boot: int = 2000,
                           pooling: str = "cls"):
    """:func:`pose_vs_success` for each metric side by side (with a key panel when the points are numbered);
    returns ``(fig, {metric: stats}, points)``."""
    n = len(fig6_points(embodied, probe_results, metrics[0], n_boot=2, pooling=pooling))
    numbered = n > NUMBERED_ABOVE
    width = [1.0] * len(metrics) + ([0.45] if numbered else [])
    fig, axes = plt.subplots(1, len(width), figsize=(5.6 * sum(width), 4.4), squeeze=False,
                             gridspec_kw={"width_ratios": width})
    stats, points = {}, []
    for ax, m in zip(axes[0], metrics):
        _, stats[m], pts = pose_vs_success(embodied, probe_results, ax=ax, metric=m, n_boot=n_boot, pooling=pooling,
                                           numbered=numbered)
        points.append(pts.assign(metric=m))
    if numbered:
        key = axes[0][-1]
        key.axis("off")
        key.text(0.0, 1.0, "\n".join(f"{k:>2}  {m}" for k, m in zip(pts["key"], pts["method"])), va="top",
                 family="monospace", fontsize=7.5, transform=key.transAxes)
        key.set_title("key", fontsize=8, loc="left")
    fig.tight_layout()
    return fig, stats, pd.concat(points, ignore_index=True)


def ours_and_paper_chart(summary: dict, benchmark: str = "Franka Kitchen"):
    """Two panels: our methods' benchmark mean with its 95 % two-level bootstrap interval (ceiling and controls
    included), and the paper's methods' mean ± std over runs (from its per-task table). Different encoders,
    scales and demonstrations: read side by side, never as one ranking."""
    ours = summary["methods"]
    paper = summary["paper_benchmark_means"]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6), gridspec_kw={"width_ratios": [max(2, len(ours)), len(paper)]})
    names = list(summary["pixel_methods"]) + ([summary["ceiling"]] if summary.get("ceiling") else [])
    est = np.array([ours[m]["mean"]["estimate"] for m in names])
    lo = np.array([ours[m]["mean"]["lo"] for m in names])
    hi = np.array([ours[m]["mean"]["hi"] for m in names])
    colors = ["0.3" if m == summary.get("ceiling") else ("tab:gray" if m.startswith("control") else "tab:blue")
              for m in names]
    a.bar(range(len(names)), est, yerr=[est - lo, hi - est], capsize=3, color=colors)
    a.set_xticks(range(len(names)), names, rotation=25, ha="right", fontsize=8)
    a.set_ylabel("mean success rate (%)")
    a.set_title(f"ours: {benchmark} (lite), 95 % CI", fontsize=10)
    pm = sorted(paper, key=lambda m: -paper[m]["mean"])
    b.bar(range(len(pm)), [paper[m]["mean"] for m in pm], yerr=[paper[m]["std"] for m in pm], capsize=3,
          color=["tab:red" if m == "SPA" else "tab:orange" for m in pm])
    b.set_xticks(range(len(pm)), pm, rotation=25, ha="right", fontsize=8)
    b.set_title(f"paper: {benchmark}, mean ± std over runs", fontsize=10)
    for ax in (a, b):
        ax.set_ylim(0, 105)
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return fig


__all__ = ["ours_and_paper_chart", "success_bar_chart", "interval_bar_chart", "resolution_chart", "find_probe_results", "fig6_points",
           "pose_vs_success", "pose_vs_success_figure", "POSE_METRICS"]
