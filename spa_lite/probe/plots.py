"""Figures of the pose probe: predicted vs true relative rotation angle, errors per encoder."""
from __future__ import annotations

from typing import Sequence

import numpy as np
import pandas as pd

from spa_lite.probe.run import display_name


def plot_rotation_angles(pairs: dict[str, pd.DataFrame], seed: int | None = None, ax=None):
    """Scatter of predicted against true relative rotation angle (deg) on the held-out pairs.

    pairs: encoder name → its ``pairs.csv`` frame; ``seed`` picks one probe seed (None = all).
    A perfect probe lies on the diagonal; one that learned nothing is a horizontal band.
    """
    import matplotlib.pyplot as plt

    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(5.2, 4.6))
    top = 0.0
    for name, df in pairs.items():
        d = df if seed is None else df[df["seed"] == seed]
        r = np.corrcoef(d["true_angle_deg"], d["pred_angle_deg"])[0, 1] if len(d) > 2 else float("nan")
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
    """Bars (mean ± std over seeds) of translation and rotation error per encoder, mean predictor dashed."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(8.5, 3.4))
    names = [display_name(r["encoder"]) for r in results]
    x = np.arange(len(names))
    for ax, (metric, label) in zip(axes, [("translation_error", "translation error (normalised units)"),
                                          ("rotation_error_deg", "rotation error (deg)")]):
        ax.bar(x, [r[metric]["mean"] for r in results], yerr=[r[metric]["std"] for r in results], capsize=3,
               color="tab:blue", label="probe (mean ± std over seeds)")
        ax.axhline(results[0]["mean_predictor"][metric], color="k", ls="--", lw=1, label="mean predictor")
        ax.set_xticks(x, [n if len(n) <= 18 else "…" + n[-17:] for n in names], rotation=20, ha="right", fontsize=7)
        ax.set_ylabel(label)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


__all__ = ["plot_rotation_angles", "plot_probe_errors"]
