"""CLI: ``python -m spa_lite.data build ...`` and ``python -m spa_lite.data info DIR``.

    python -m spa_lite.data build --family objects --scenes 16 --views 4 --size 64 --seed 0
    python -m spa_lite.data build --mix rooms:0.5,tabletop:0.5 --scenes 32 --views 4 --size 64
    python -m spa_lite.data build --family tabletop --option diversity=low --out data/lab
    python -m spa_lite.data build --family objects --scenes 1000 --views 6 --view-sampling window --window 9
    python -m spa_lite.data info data/objects_<hash>

Bad parameters exit with status 2 and a message naming the parameter, its value and what
is allowed; ``info`` verifies every checksum and exits 1 if a sample is missing or corrupt.
"""
from __future__ import annotations

import argparse
import json
import sys


def _option(text: str):
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"--option {text!r} must look like key=value")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value  # a plain string, e.g. diversity=low


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m spa_lite.data", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="build (or reuse / resume) a dataset folder")
    b.add_argument("--family", default=None, help="rooms | tabletop | objects | metaworld, or a real folder: "
                                                  "scannet:<dir> | nerfstudio:<dir>")
    b.add_argument("--mix", default=None, help="e.g. rooms:0.5,tabletop:0.5 or rooms:0.5,scannet:<dir>:0.5 "
                                               "(instead of --family)")
    b.add_argument("--scenes", type=int, default=8, help="number of scenes (≥ 1)")
    b.add_argument("--views", type=int, default=4, help="views per sample (1–8)")
    b.add_argument("--size", type=int, default=64, help="image side in px (64–224, multiple of patch size)")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--out", default=None, help="folder (default data/<family|mix>_<hash>)")
    b.add_argument("--frames", type=int, default=None, help="trajectory length per scene (default 32)")
    b.add_argument("--interval", type=int, default=None, help="frame interval between views (default per family)")
    b.add_argument("--view-sampling", default="interval",
                   help="interval (App. E.1: random start, fixed frame interval) or window (distinct random "
                        "frames inside --window consecutive frames)")
    b.add_argument("--window", type=int, default=None,
                   help="frames of the window for --view-sampling window (default frames // 4 + 1: a quarter "
                        "of the trajectory, 90° of the objects orbit)")
    b.add_argument("--samples-per-scene", type=int, default=1)
    b.add_argument("--patch-size", type=int, default=8)
    b.add_argument("--option", type=_option, action="append", default=[],
                   help="family option key=value (e.g. diversity=low, ceiling=false); repeatable")
    i = sub.add_parser("info", help="describe and verify a dataset folder")
    i.add_argument("path")
    e = sub.add_parser("export", help="write a dataset folder in ScanNet's or nerfstudio's layout")
    e.add_argument("path", help="a dataset folder (spa_lite.data build)")
    e.add_argument("--format", required=True, help="scannet | nerfstudio")
    e.add_argument("--out", required=True, help="a new or empty folder")
    args = ap.parse_args(argv)

    from spa_lite.data import build_dataset, verify
    from spa_lite.data.store import read_manifest

    try:
        if args.cmd == "build":
            if args.family is None and args.mix is None:
                raise ValueError("family=None and mix=None; allowed: --family F or --mix F:share,...")
            path = build_dataset(family=args.family, scenes=args.scenes, views=args.views, size=args.size,
                                 seed=args.seed, out=args.out, mix=args.mix, frames=args.frames,
                                 interval=args.interval, samples_per_scene=args.samples_per_scene,
                                 patch_size=args.patch_size, view_sampling=args.view_sampling,
                                 window=args.window, **dict(args.option))
            print(path)
            return 0
        if args.cmd == "export":
            from spa_lite.data.folders import export_dataset
            from spa_lite.utils.validate import check_out_dir

            check_out_dir("out", args.out)
            print(export_dataset(args.path, args.out, args.format))
            return 0
        man = read_manifest(args.path)
        if man is None:
            raise ValueError(f"path={args.path!r} holds no manifest.json; allowed: a folder made by "
                             f"`python -m spa_lite.data build`")
        status = verify(args.path)
        p = man["params"]
        print(f"{args.path}: {p['name']} mix={p['mix']} allocation={p['allocation']}")
        print(f"  samples={len(man['samples'])} views={p['views']} size={p['size']} seed={p['seed']} "
              f"frames={p['frames']} view_sampling={p.get('view_sampling', 'interval')} "
              f"{'window=' + str(p['window']) if 'window' in p else 'interval=' + str(p['interval'])} "
              f"complete={man['complete']}")
        print(f"  ok={len(status['ok'])} missing={len(status['missing'])} corrupt={len(status['corrupt'])}")
        return 0 if man["complete"] and not status["missing"] and not status["corrupt"] else 1
    except ValueError as e:  # bad parameters: argparse-style exit status
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
