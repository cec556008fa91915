"""The measurements behind the instruments' sensitivity table (issues 26 and 32), resumable.

    MUJOCO_GL=egl .venv/bin/python scripts/instrument_runs.py pose   # camera-pose probe, every row, 2 readouts
    MUJOCO_GL=egl .venv/bin/python scripts/instrument_runs.py dense  # depth / normal probes, linear + dpt heads
    MUJOCO_GL=egl .venv/bin/python scripts/instrument_runs.py dense --scenes 1000 --heads dpt  # 5x the scenes

Each writes under ``results/instruments/<instrument>/`` (``dense_<scenes>/`` for another number of scenes); ``python -m spa_lite.probe.sensitivity
results/instruments`` then writes the sensitivity table. Reruns skip finished rows.
"""
from __future__ import annotations

import argparse
import sys

ENCODERS = ["random:tiny", "zoo:mae-tiny-2k", "zoo:mae-tiny-5k", "zoo:spa-tiny-5k", "zoo:spa-tiny-maeinit-2k",
            "zoo:sup-depth-5k", "zoo:sup-xyz-5k"]
POSE_DATA = dict(family="objects", scenes=1000, views=6, size=64, seed=0)  # the study's probe set
# the dense rows add the 1k / 2k snapshots of the same runs: at how many steps is the positive control seen?
DENSE_ENCODERS = ENCODERS + ["zoo:spa-tiny-1k", "zoo:spa-tiny-2k", "zoo:sup-depth-2k", "zoo:sup-xyz-2k"]
from spa_lite.probe.dense import INSTRUMENT_DATA as DENSE_DATA  # noqa: E402  (scenes the zoo never trained on)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("instrument", choices=["pose", "dense"])
    ap.add_argument("--out", default="results/instruments")
    ap.add_argument("--encoders", nargs="+", default=None, help="default: every row of the instrument")
    ap.add_argument("--scenes", type=int, default=DENSE_DATA["scenes"], help="dense: scenes of the probe set")
    ap.add_argument("--heads", nargs="+", default=["linear", "dpt"], help="dense: probe heads")
    a = ap.parse_args(argv)
    from spa_lite.data import build_dataset

    if a.instrument == "pose":
        from spa_lite.probe import dataset_options, run_probes
        from spa_lite.probe.train import ProbeConfig

        data = build_dataset(progress=True, **POSE_DATA, **dataset_options("controlled"))
        run_probes(a.encoders or ENCODERS, data, f"{a.out}/pose", poolings=["cls", "grid2x2"],
                   controls=["constant", "noise", "pixels8", "pose:0.1", "pose:0.3"], seeds=1,
                   cfg=ProbeConfig(epochs=100, batch_size=256), protocol="controlled", n_boot=2000)
    else:
        from spa_lite.probe.dense import run_dense_probes

        data = build_dataset(progress=True, **{**DENSE_DATA, "scenes": a.scenes})
        folder = "dense" if a.scenes == DENSE_DATA["scenes"] else f"dense_{a.scenes}"
        run_dense_probes(a.encoders or DENSE_ENCODERS, data, f"{a.out}/{folder}", tasks=("depth", "normals"),
                         heads=tuple(a.heads), n_boot=2000)
    return 0


if __name__ == "__main__":
    sys.exit(main())
