"""Generation speed of spa_lite.data: views per second per family at 64 and 128 px.

    OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python benchmarks/bench_data.py [--scenes 4 --views 4]

Each cell is a full ``build_dataset`` into a temporary folder (scene generation, MuJoCo
model compile, RGB + depth + segmentation passes, npz compression, atomic writes), one
process. Meta-World is timed twice: with its 8 default tasks (each new task's
``gym.make`` costs ~2 s, paid once per build) and with one task (the steady state).
Prints a table and writes ``results/bench/data.json`` with the environment.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from spa_lite.data import FAMILIES, build_dataset
from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_json

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--views", type=int, default=4)
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    ap.add_argument("--families", nargs="+", default=list(FAMILIES))
    ap.add_argument("--out", default=str(ROOT / "results" / "bench" / "data.json"))
    args = ap.parse_args()
    rows = []
    build_dataset(family="objects", scenes=1, views=1, size=64, seed=99,
                  out=tempfile.mkdtemp(prefix="spa_warm_"), progress=False)  # GL check, imports
    cells = [(f, {}) for f in args.families]
    if "metaworld" in args.families:  # steady state: one task, its env made once and re-used
        cells.append(("metaworld", {"tasks": ("drawer-open-v3",)}))
    for fam, opts in cells:
        for size in args.sizes:
            with tempfile.TemporaryDirectory(prefix="spa_bench_") as tmp:
                t0 = time.perf_counter()
                build_dataset(family=fam, scenes=args.scenes, views=args.views, size=size, seed=0,
                              out=Path(tmp) / "d", progress=False, **opts)
                dt = time.perf_counter() - t0
            n = args.scenes * args.views
            label = fam + ("[1 task]" if opts else "")
            rows.append({"family": label, "size": size, "scenes": args.scenes, "views": n,
                         "seconds": round(dt, 3), "views_per_s": round(n / dt, 2),
                         "s_per_scene": round(dt / args.scenes, 3)})
            print(f"{label:18s} {size:4d}px  {n:3d} views  {dt:7.2f} s  {n / dt:7.1f} views/s  "
                  f"{dt / args.scenes:6.2f} s/scene", flush=True)
    atomic_write_json(args.out, {"params": vars(args), "rows": rows, "environment": environment_info()})
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
