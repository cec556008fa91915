"""The paper's three ablations on the dense normal / depth probes (issue 26, item 6), resumable.

    MUJOCO_GL=egl .venv/bin/python scripts/ablation_runs.py mask_ratio                 # pre-train + probe every point
    MUJOCO_GL=egl .venv/bin/python scripts/ablation_runs.py mask_ratio --pretrain-only --points mr0.00-CDS MAE

Every point is pre-trained at the same budget (BUDGET below; the zoo's batch, views and image size, 1000
steps like the ``spa-tiny-1k`` release) on ``rooms`` (the dataset ablation: its mixes), with MAE, random init
and the ``sup-depth`` positive control trained on the same data at the same budget as points, then scored by
the dense probes on the instrument's 1000-scene probe set (``spa_lite.probe.dense.INSTRUMENT_DATA``, which no
point trains on), beside the constant control and the zoo's positive controls. ``--pretrain-only`` runs the
pre-training alone (two processes can share the points; the run folders are keyed by configuration), and a
later call without it probes what is trained. Results: ``results/ablations/dense_<name>/``; the probe rows of all
three ablations in ``results/ablations/dense_rows/`` (a point the ablations share is probed once).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

BUDGET = dict(steps=1000, scenes=96, views=4, size=64, batch_size=2, seed=0)
POSITIVE = ("zoo:sup-depth-2k",)  # the zoo's positive control, drawn as a reference line
# one learning rate instead of the instrument's grid (1e-3, 1e-2): on the 1000-scene set 1e-3 won every row of the
# instrument's table, and 1e-2 left the depth probe at the constant; every row of an ablation uses the same probe
DENSE_OPTIONS = {"lr_grid": [1e-3]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("ablation", choices=["mask_ratio", "loss", "dataset"])
    ap.add_argument("--points", nargs="+", default=None, help="point names (default: every point + baselines)")
    ap.add_argument("--pretrain-only", action="store_true")
    ap.add_argument("--out", default=None, help="default: results/ablations/dense_<ablation>")
    ap.add_argument("--runs-dir", default="results/ablations/runs")
    ap.add_argument("--dense-scenes", type=int, default=1000, help="scenes of the dense probe set (200 or 1000)")
    a = ap.parse_args(argv)
    from spa_lite import ablations
    from spa_lite.data import build_dataset

    if a.pretrain_only:
        b = BUDGET
        for pl in ablations.plan(a.ablation, b["steps"], b["scenes"], b["views"], b["size"], seed=b["seed"],
                                 batch_size=b["batch_size"], points=a.points, controls=True):
            ablations.pretrain_point(pl, a.runs_dir)  # the run folder run_ablation uses
        return 0
    from spa_lite.probe.dense import INSTRUMENT_DATA
    from spa_lite.plots import save_figure

    b = BUDGET
    dense = build_dataset(progress=True, **{**INSTRUMENT_DATA, "scenes": a.dense_scenes})
    out = a.out or f"results/ablations/dense_{a.ablation}"
    df = ablations.run_ablation(a.ablation, out, steps=b["steps"], scenes=b["scenes"], views=b["views"], size=b["size"],
                                batch_size=b["batch_size"], seed=b["seed"], points=a.points, controls=True,
                                instrument="dense", dense_data=dense, positive_controls=list(POSITIVE),
                                dense_options=DENSE_OPTIONS,
                                runs_dir=a.runs_dir, dense_dir=f"{Path(out).parent}/dense_rows", progress=True)
    print(ablations.paper_table(df, a.ablation).to_string())
    print(ablations.dense_calibration(df))
    save_figure(ablations.plot_ablation(df, a.ablation, reference=ablations.read_reference(out)),
                f"figures/ablation_{a.ablation}_dense")
    return 0


if __name__ == "__main__":
    sys.exit(main())
