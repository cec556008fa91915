"""Calibrate the Meta-World BC instrument with its positive control (issue 26): can it see?

    MUJOCO_GL=egl .venv/bin/python scripts/embodied_calibration.py --tasks vc1        # the reported default run
    MUJOCO_GL=egl .venv/bin/python scripts/embodied_calibration.py --budget paper --no-ceiling \
        --encoders zoo:sup-state-metaworld-5k random:tiny --out results/instruments/embodied_paper

``zoo:sup-state-metaworld-5k`` ([CLS] trained to regress the simulator's state behind demo frames of
demo seed family 7) beside random init, the raw-pixel control and the privileged-state ceiling, at the
``default`` budget (10 demos, 3 seeds x 5 episodes, 100 BC epochs, VC-1's 500-step horizon, [CLS]) — the
settings of our Fig. 6, whose cached (task, seed) records of random init, pixels and the ceiling are
reused when copied into ``--out`` (they resume when their parameters match). The tasks default to the
two of Fig. 6 with the most room between random init and the ceiling (assembly 0 vs 100 %,
button-press-topdown 33 vs 100 %).
"""
from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", default="assembly,button-press-topdown")
    ap.add_argument("--out", default="results/instruments/embodied")
    ap.add_argument("--encoders", nargs="+",
                    default=["zoo:sup-state-metaworld-5k", "random:tiny", "control:pixels8"])
    ap.add_argument("--budget", default="default", help="named embodied budget (default, paper, ...)")
    ap.add_argument("--no-ceiling", action="store_true", help="leave out the privileged-state ceiling")
    a = ap.parse_args(argv)
    from spa_lite.embodied.compare import comparison_table, difference_table, run_comparison

    cmp = run_comparison(a.encoders, a.out, budget=a.budget, ceiling=not a.no_ceiling, tasks=a.tasks.split(","),
                         progress=True)
    print(comparison_table(cmp.summary).to_string())
    print(difference_table(cmp.summary).to_string())
    return 0


if __name__ == "__main__":
    sys.exit(main())
