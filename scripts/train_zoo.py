"""Train (or resume) the encoders the kit ships (issue 16), one after another, one thread each.

    OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python scripts/train_zoo.py            # all, in order
    OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python scripts/train_zoo.py --only spa-tiny
    .venv/bin/python scripts/train_zoo.py --list

Every entry of ``spa_lite.zoo.RECIPES`` is a pre-training run (``spa_lite.pretrain.run`` on its
recorded overrides) in ``results/zoo/runs/<recipe>`` that keeps snapshots at its release steps.
The runner resumes bit-identically, so killing this script at any moment loses at most the last
checkpoint interval; running it again goes on where it stopped. ``--stop-after N`` ends each
invocation after N steps of the current run (for working in slices). Releasing a snapshot into
``data/encoders/`` is a separate step: ``python -m spa_lite.zoo release ...``.
"""
from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    from spa_lite.zoo import RECIPES, train_recipe

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", nargs="+", default=None, help=f"recipes to run, from {list(RECIPES)}")
    ap.add_argument("--root", default="results/zoo", help="folder for data and runs")
    ap.add_argument("--stop-after", type=int, default=None, help="steps per invocation (then stop, resumable)")
    ap.add_argument("--list", action="store_true", help="print the recipes and exit")
    a = ap.parse_args(argv)
    if a.list:
        for name, r in RECIPES.items():
            print(f"{name:22s} {r['method']:4s} steps={r['steps']:6d} releases={list(r['releases'])} "
                  f"overrides={r.get('overrides', {})}")
        return 0
    names = a.only or list(RECIPES)
    bad = [n for n in names if n not in RECIPES]
    if bad:
        print(f"error: --only {bad} unknown; allowed: {list(RECIPES)}", file=sys.stderr)
        return 2
    for n in names:
        train_recipe(n, root=a.root, stop_after=a.stop_after)
    return 0


if __name__ == "__main__":
    sys.exit(main())
