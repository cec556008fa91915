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
    ap.add_argument("--folders", action="store_true",
                    help="also time reading a ScanNet-sized folder (1296x968 JPEG colour, 640x480 depth), with the "
                         "decode pool and without")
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
    if args.folders:
        rows += folder_rows(args)
    atomic_write_json(args.out, {"params": vars(args), "rows": rows, "environment": environment_info()})
    print(f"wrote {args.out}")


def _scannet_folder(root: Path, scenes: int, frames: int) -> Path:
    """ScanNet's layout at its sizes: smooth random colour (JPEG q90), millimetre depth, poses along a line."""
    import numpy as np
    from PIL import Image

    rng = np.random.default_rng(0)
    kd = np.array([[577.6, 0, 319.5, 0], [0, 577.6, 239.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    base = np.asarray(Image.fromarray(rng.integers(0, 255, (61, 81, 3), dtype=np.uint8)).resize((1296, 968)))
    for s in range(scenes):
        d = root / f"scene{s:04d}_00"
        for sub in ("color", "depth", "pose", "intrinsic"):
            (d / sub).mkdir(parents=True, exist_ok=True)
        np.savetxt(d / "intrinsic" / "intrinsic_depth.txt", kd)
        np.savetxt(d / "intrinsic" / "intrinsic_color.txt", kd * [[2.025], [2.017], [1], [1]])
        for i in range(frames):
            Image.fromarray(np.roll(base, 7 * i, axis=1)).save(d / "color" / f"{i}.jpg", quality=90)
            Image.fromarray((1500 + 10 * rng.integers(0, 100, (480, 640))).astype(np.uint16)).save(d / "depth" / f"{i}.png")
            pose = np.eye(4)
            pose[0, 3] = 0.02 * i
            np.savetxt(d / "pose" / f"{i}.txt", pose)
    return root


def folder_rows(args) -> list[dict]:
    """Views per second of a ScanNet-sized folder read into samples, with 1 and 4 decode threads."""
    from spa_lite.data import folders

    rows = []
    frames = max(11 * args.views, 40)  # interval 10 (ScanNet's default) x (views - 1) + 1 and more
    with tempfile.TemporaryDirectory(prefix="spa_bench_scannet_") as tmp:
        src = _scannet_folder(Path(tmp) / "scannet", args.scenes, frames)
        for size in args.sizes:
            for workers in (1, folders.DECODE_WORKERS):
                folders.DECODE_WORKERS = workers
                t0 = time.perf_counter()
                build_dataset(family=f"scannet:{src}", scenes=args.scenes, views=args.views, size=size, seed=0,
                              samples_per_scene=4, out=Path(tmp) / f"d{size}_{workers}", progress=False)
                dt = time.perf_counter() - t0
                n = args.scenes * args.views * 4
                label = f"scannet[{workers} thr]"
                rows.append({"family": label, "size": size, "scenes": args.scenes, "views": n, "seconds": round(dt, 3),
                             "views_per_s": round(n / dt, 2), "s_per_scene": round(dt / args.scenes, 3)})
                print(f"{label:18s} {size:4d}px  {n:3d} views  {dt:7.2f} s  {n / dt:7.1f} views/s  "
                      f"{dt / args.scenes:6.2f} s/scene", flush=True)
            folders.DECODE_WORKERS = 4
    return rows


if __name__ == "__main__":
    main()
