"""Figures of the pose probe: predicted vs true relative rotation angle, errors per row with intervals."""
from __future__ import annotations

from typing import Sequence

import numpy as np
import pandas as pd

from spa_lite.probe.tables import _order, display_name, result_label


def plot_rotation_angles(pairs: dict[str, pd.DataFrame], seed: int | None = None, ax=None):
    """Scatter of predicted against true relative rotation angle (deg) on the held-out pairs.

    pairs: row label → its ``pairs.csv`` frame; ``seed`` picks one probe seed (None = all).
    A perfect probe lies on the diagonal; one that learned nothing is a horizontal band.
    """
    import matplotlib.pyplot as plt

    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(5.2, 4.6))
    top = 0.0
    for name, df in pairs.items():
        d = df if seed is None else df[df["seed"] == seed]
        ok = len(d) > 2 and d["pred_angle_deg"].std() > 0 and d["true_angle_deg"].std() > 0
        r = np.corrcoef(d["true_angle_deg"], d["pred_angle_deg"])[0, 1] if ok else float("nan")
        ax.scatter(d["true_angle_deg"], d["pred_angle_deg"], s=6, alpha=0.5,
                   label=f"{display_name(name)} (r = {r:.2f}, err {d['rotation_error_deg'].mean():.1f}°)")
        top = max(top, float(d["true_angle_deg"].max()), float(d["pred_angle_deg"].max()))
    ax.plot([0, top], [0, top], "k--", lw=1, label="perfect (y = x)")
    ax.set_xlabel("true relative rotation angle (deg)")
    ax.set_ylabel("predicted relative rotation angle (deg)")
    ax.set_title("Camera-pose probe on held-out scenes")
    ax.legend(fontsize=7, loc="upper left")
    return fig


def plot_probe_errors(results: Sequence[dict]):
    """Horizontal bars of held-out translation and rotation error per row (controls first, grey),
    with the 95 % interval over held-out scenes (or ± std over seeds for results without one),
    the train error as a marker and the best constant's interval as a band."""
    import matplotlib.pyplot as plt

    rows = _order(results)
    names = [result_label(r) for r in rows]
    y = np.arange(len(rows))
    fig, axes = plt.subplots(1, 2, figsize=(10, 0.35 * len(rows) + 1.6), sharey=True)
    for ax, (metric, k, label) in zip(axes, [("translation_error", 1e2, "translation error (×10⁻², normalised)"),
                                            ("rotation_error_deg", 1.0, "rotation error (deg)")]):
        est, lo, hi = [], [], []
        for r in rows:
            iv = r.get("interval", {}).get(metric)
            if iv is not None:
                est.append(iv["estimate"] * k), lo.append(iv["lo"] * k), hi.append(iv["hi"] * k)
            else:
                m, s = r[metric]["mean"] * k, r[metric]["std"] * k
                est.append(m), lo.append(m - s), hi.append(m + s)
        est, lo, hi = map(np.asarray, (est, lo, hi))
        colours = ["0.6" if r.get("params", {}).get("control") else "tab:blue" for r in rows]
        ax.barh(y, est, xerr=[est - lo, hi - est], color=colours, capsize=2,
                label="held-out error, 95 % CI over scenes (controls grey, encoders blue)")
        tr = [(r.get("train_error") or {}).get(metric, np.nan) * k for r in rows]
        ax.plot(tr, y, "k|", ms=10, mew=2, label="train error")
        base = rows[0].get("mean_predictor_interval", {}).get(metric)
        if base is not None:
            ax.axvspan(base["lo"] * k, base["hi"] * k, color="tab:red", alpha=0.15, label="best constant (95 % CI)")
        ax.set_xlabel(label)
    axes[0].set_yticks(y, [n if len(n) <= 30 else "…" + n[-29:] for n in names], fontsize=7)
    axes[0].invert_yaxis()
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=7, frameon=False)
    fig.suptitle("Camera-pose probe: held-out error per row (lower is better)", fontsize=9)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return fig


__all__ = ["plot_rotation_angles", "plot_probe_errors"]
