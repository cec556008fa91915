"""Does embodied success track the features' effective rank better than the pose error? (issue 32, item 3)

    MUJOCO_GL=egl .venv/bin/python scripts/fig6_collapse.py

For every encoder of our Fig. 6 (``data/fig6``: Meta-World BC success over the five VC-1 tasks, and the
pose probe's [CLS] translation error), the collapse diagnostic (:mod:`spa_lite.probe.collapse`) on the pose
probe's fixed held-out image set (the first 64 held-out views of the 1000-scene ``objects`` set), then
Spearman's ρ of success against each of RankMe ([CLS]), the [CLS] across-image variance share and the pose
error, with a bootstrap interval over encoders. Writes ``data/reported/fig6_collapse/{points.csv,
result.json}`` and ``figures/fig6_collapse.{png,pdf}``.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

FIG6 = Path("data/fig6")
OUT = Path("data/reported/fig6_collapse")
PROBE_DATA = dict(family="objects", scenes=1000, views=6, size=64, seed=0, view_sampling="window", window=9)


def spec_of(method: str) -> str:
    if method.startswith("zoo-"):
        return "zoo:" + method[4:]
    if method.startswith("random-tiny"):
        rest = method[len("random-tiny"):]
        return "random:tiny" + (":" + rest[1:] if rest else "")
    raise ValueError(method)


def spearman_ci(x, y, n_boot: int = 2000, seed: int = 0) -> dict:
    from scipy.stats import spearmanr

    x, y = np.asarray(x, float), np.asarray(y, float)
    rho = float(spearmanr(x, y).statistic)
    rng = np.random.default_rng(seed)
    reps = []
    for _ in range(n_boot):
        i = rng.integers(0, len(x), len(x))
        if np.ptp(x[i]) > 0 and np.ptp(y[i]) > 0:
            reps.append(spearmanr(x[i], y[i]).statistic)
    lo, hi = np.nanquantile(reps, [0.025, 0.975])
    return {"rho": rho, "lo": float(lo), "hi": float(hi), "p": float(spearmanr(x, y).pvalue), "n": int(len(x))}


def main() -> int:
    import matplotlib.pyplot as plt

    from spa_lite import load_encoder
    from spa_lite.data import build_dataset, load_dataset
    from spa_lite.plots import save_figure
    from spa_lite.probe.collapse import dataset_images, encoder_collapse
    from spa_lite.probe.run import slug
    from spa_lite.utils.env import environment_info
    from spa_lite.utils.io import atomic_write_csv, atomic_write_json

    res = pd.read_csv(FIG6 / "embodied" / "results.csv")
    success = res.groupby("method")["value"].mean()
    images = dataset_images(load_dataset(build_dataset(progress=False, **PROBE_DATA), split="val"), 64)
    rows = []
    for method, s in success.items():
        if method in ("state-oracle", "control-pixels8"):
            continue
        spec = spec_of(method)
        probe = json.loads((FIG6 / "probe" / slug(spec) / "result.json").read_text())
        c = encoder_collapse(load_encoder(spec), images)
        rows.append({"method": method, "encoder": spec, "success": float(s),
                     "pose_translation_error": probe["interval"]["translation_error"]["estimate"],
                     "rankme_cls": c["cls"]["rankme"], "rankme_patch": c["patch"]["rankme"],
                     "variance_share_cls": c["cls"]["variance_share"],
                     "variance_share_patch": c["patch"]["variance_share"], "sd_median_cls": c["cls"]["sd_median"]})
    pts = pd.DataFrame(rows).sort_values("success", ascending=False)
    keys = ("rankme_cls", "rankme_patch", "variance_share_cls", "pose_translation_error")
    stats = {k: spearman_ci(pts[k], pts["success"]) for k in keys}
    trained = pts[~pts["method"].str.startswith("random")]
    stats_trained = {k: spearman_ci(trained[k], trained["success"]) for k in keys}
    OUT.mkdir(parents=True, exist_ok=True)
    atomic_write_csv(OUT / "points.csv", pts)
    atomic_write_json(OUT / "result.json", {"spearman_vs_success": stats,
                                            "spearman_vs_success_trained_only": stats_trained,
                                            "images": int(images.shape[0]),
                                            "image_set": {"data": PROBE_DATA, "split": "val", "first": 64},
                                            "success": "mean Meta-World success (%) over the five VC-1 tasks, "
                                                       "seeds and episodes (data/fig6, [CLS] readout)",
                                            "command": "python scripts/fig6_collapse.py",
                                            "environment": environment_info()})
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for ax, (k, label) in zip(axes, [("rankme_cls", "RankMe of [CLS] (effective rank)"),
                                     ("variance_share_cls", "[CLS] across-image variance share"),
                                     ("pose_translation_error", "pose probe translation error (normalised)")]):
        rnd = pts["method"].str.startswith("random")
        ax.scatter(pts.loc[~rnd, k], pts.loc[~rnd, "success"], label="trained (zoo)", color="C0")
        ax.scatter(pts.loc[rnd, k], pts.loc[rnd, "success"], label="random init", color="C3", marker="s")
        st = stats[k]
        ax.set_title(f"Spearman ρ = {st['rho']:.2f} [{st['lo']:.2f}, {st['hi']:.2f}], n = {st['n']}", fontsize=10)
        ax.set_xlabel(label)
        ax.set_ylabel("Meta-World success (%, 5 VC-1 tasks)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Our Fig. 6 encoders: success against the collapse diagnostic and the pose error")
    fig.tight_layout()
    print(save_figure(fig, Path("figures") / "fig6_collapse"))
    print(pts.to_string(index=False))
    print(json.dumps({"all": stats, "trained only": stats_trained}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
