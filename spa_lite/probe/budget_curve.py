"""At what budget does an instrument see its positive control? (issue 26, item 7)

The dense probes score every snapshot of the same pre-training runs (the zoo's 1k / 2k / 5k releases
and random init, which is step 0 of each) on two sizes of the held-out probe set: ``ROOT/dense`` (200
scenes) and ``ROOT/dense_<N>`` (N scenes, e.g. 1000). Each point of the curve is *random init − the
snapshot* in the probe's primary metric (positive: the snapshot errs less), paired over the held-out
scenes, with its 95 % interval and a Holm correction over each probe set's table. A positive control's
curve crossing zero marks the budget at which the instrument starts to see; a method's curve that stays
on zero while its positive control's rises says the method, not the instrument, is what is missing.

``python -m spa_lite.probe.budget_curve ROOT [--csv F] [--figure F]`` writes the curve as a CSV and a
figure; both are generated from the probe folders and nothing else.
"""
from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import tyro

from spa_lite.probe.sensitivity import BASELINE, compare_rows, dense_folders, dense_instruments
from spa_lite.stats import add_holm

# recipe of a zoo release → (label, role); the step count is read from the release name
RECIPES = {"random": ("random init, another seed (the seed-to-seed floor)", "floor"),
           "sup-depth": ("sup-depth (positive control)", "control"),
           "sup-xyz": ("sup-xyz (positive control)", "control"),
           "spa-tiny": ("SPA", "method"), "mae-tiny": ("MAE", "method")}
_RELEASE = re.compile(r"^zoo:(?P<recipe>.+)-(?P<k>\d+)k$")


_RANDOM = re.compile(r"^random:tiny:(?P<seed>[1-9]\d*)$")


def parse_release(spec: str) -> tuple[str, int] | None:
    """``zoo:spa-tiny-2k`` → (``spa-tiny``, 2000); ``random:tiny:1`` (random init, another seed than the
    baseline's) → (``random``, 0); None for anything else."""
    if _RANDOM.match(spec):
        return "random", 0
    m = _RELEASE.match(spec)
    if not m or m["recipe"] not in RECIPES:
        return None
    return m["recipe"], int(m["k"]) * 1000


def curve_frame(root: str | Path, n_boot: int = 2000) -> pd.DataFrame:
    """One row per (probe set, task, head, snapshot): random init − snapshot with its interval and Holm p
    (over that probe set's rows). Columns: scenes, heldout_scenes, task, head, metric, recipe, label, role,
    steps, better_by, lo, hi, p_value, p_holm, resolved_holm, failed_fit."""
    rows = []
    for folder in dense_folders(Path(root)):
        table = []
        for inst in dense_instruments(folder):
            if BASELINE not in inst.values:
                continue
            for spec in inst.values:
                rec = parse_release(spec)
                if rec is None:
                    continue
                c = compare_rows(inst, spec, BASELINE, n_boot)
                failed = c["failed_fit"] is not None and spec in c["failed_fit"]
                head = inst.readout.split(" (")[0]
                recipe, label = rec[0], RECIPES[rec[0]][0]
                if recipe == "random":  # one row per seed: each is its own line of the table
                    seed = spec.rsplit(":", 1)[1]
                    recipe, label = f"random-{seed}", f"random init, seed {seed} (the seed-to-seed floor)"
                table.append({"folder": folder.name, "heldout_scenes": c["n_scenes"], "task": inst.name,
                              "head": head, "metric": inst.metric, "recipe": recipe, "label": label,
                              "role": RECIPES[rec[0]][1], "steps": rec[1], "better_by": c["a_better_by"],
                              "lo": c["lo"], "hi": c["hi"], "p_value": None if failed else c["p_value"],
                              "failed_fit": failed})
        add_holm(table)
        rows += table
    if not rows:
        raise ValueError(f"root={str(root)!r}: no dense probe folder with random init and zoo snapshots")
    df = pd.DataFrame(rows).sort_values(["folder", "task", "head", "recipe", "steps"], kind="stable")
    return df.reset_index(drop=True)


def first_seen(df: pd.DataFrame) -> pd.DataFrame:
    """Per (probe set, task, head, recipe): the fewest steps at which the snapshot is better than random init
    after Holm (NaN: at none of the measured steps)."""
    out = []
    for key, g in df.groupby(["folder", "heldout_scenes", "task", "head", "recipe", "label"], sort=False):
        seen = g[(g["resolved_holm"] == True) & (g["better_by"] > 0)]  # noqa: E712 (None-aware)
        out.append(dict(zip(["folder", "heldout_scenes", "task", "head", "recipe", "label"], key),
                        steps_measured=", ".join(str(int(s)) for s in g["steps"]),
                        first_seen=float(seen["steps"].min()) if len(seen) else float("nan")))
    return pd.DataFrame(out)


def plot_curve(df: pd.DataFrame):
    """A grid of panels (rows: task, columns: head): random init − snapshot against pre-training steps, one line
    per recipe and probe-set size (solid: the larger set), 95 % intervals; filled markers are better than random
    init after Holm. One legend for the figure, below the panels."""
    import matplotlib.pyplot as plt

    tasks, heads = list(dict.fromkeys(df["task"])), list(dict.fromkeys(df["head"]))
    fig, axes = plt.subplots(len(tasks), len(heads), figsize=(5.8 * len(heads), 3.9 * len(tasks) + 0.9),
                             squeeze=False)
    colors = {"sup-depth": "C2", "sup-xyz": "C4", "spa-tiny": "C0", "mae-tiny": "C1", "random": "0.4"}
    sizes = sorted(df["heldout_scenes"].unique())
    steps = sorted(df["steps"].unique())
    legend = {}
    for i, task in enumerate(tasks):
        for j, head in enumerate(heads):
            ax = axes[i][j]
            sub = df[(df["task"] == task) & (df["head"] == head)]
            if sub.empty:
                ax.set_visible(False)
                continue
            for (recipe, n), g in sub.groupby(["recipe", "heldout_scenes"], sort=False):
                g = g.sort_values("steps")
                big = n == max(sizes)
                off = (sizes.index(n) - (len(sizes) - 1) / 2) * 70  # side by side at each step
                x = g["steps"].to_numpy(float) + off
                y = g["better_by"].to_numpy(float)
                err = np.vstack([y - g["lo"].to_numpy(float), g["hi"].to_numpy(float) - y])
                color = colors.get("random" if recipe.startswith("random") else recipe, "k")
                line = ax.errorbar(x, y, yerr=err, color=color, ls="-" if big else "--",
                                   marker="o" if big else "s", mfc="none", capsize=3, lw=1.4 if big else 1.0)
                legend.setdefault(f"{g['label'].iloc[0]}, {n} held-out scenes", line)
                res = g["resolved_holm"].fillna(False).astype(bool).to_numpy() & (y > 0)
                ax.plot(x[res], y[res], "o" if big else "s", color=color)
            ax.axhline(0, color="0.3", lw=0.8)
            unit = "deg" if task == "normals" else "AbsRel"
            ax.set_xticks(steps)
            ax.set_xlabel("pre-training steps (batch 2, 64 px; the zoo's runs)")
            ax.set_ylabel(f"random init − snapshot [{unit}]\n(> 0: the snapshot is better)")
            ax.set_title(f"{task}, {head} probe", fontsize=10)
    fig.legend(list(legend.values()), list(legend), loc="lower center", ncol=min(4, len(legend)), fontsize=8,
               frameon=False)
    fig.suptitle("When does the dense instrument see its positive control? (95 % paired scene-bootstrap intervals; "
                 "filled: better than random init after Holm)", fontsize=10)
    fig.tight_layout(rect=(0, 0.06 + 0.02 * (len(legend) // 4), 1, 1))
    return fig


@dataclass
class CurveArgs:
    """Write the dense instrument's budget curve (CSV and figure) from ROOT's dense probe folders."""

    root: tyro.conf.Positional[str]
    """folder holding dense/ and dense_<N>/ probe folders"""
    csv: str | None = None
    """default: ROOT/budget_curve.csv"""
    figure: str = "figures/dense_budget_curve"
    """PNG + PDF path without suffix"""


def main(argv=None) -> int:
    from spa_lite.plots import save_figure
    from spa_lite.utils.io import atomic_write_csv
    from spa_lite.utils.tyro_cli import parse_cli

    a, code = parse_cli(CurveArgs, argv, prog="python -m spa_lite.probe.budget_curve", description=__doc__)
    if a is None:
        return code
    try:
        df = curve_frame(a.root)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    atomic_write_csv(Path(a.csv) if a.csv else Path(a.root) / "budget_curve.csv", df)
    save_figure(plot_curve(df), a.figure)
    print(first_seen(df).to_string(index=False))
    return 0


__all__ = ["RECIPES", "parse_release", "curve_frame", "first_seen", "plot_curve"]

if __name__ == "__main__":
    sys.exit(main())
