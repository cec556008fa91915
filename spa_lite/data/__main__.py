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

import json
import sys
from dataclasses import dataclass
from typing import Annotated, Union

import tyro


@dataclass
class Build:
    """build (or reuse / resume) a dataset folder"""

    family: str | None = None
    """rooms | tabletop | objects | metaworld, or a real folder: scannet:<dir> | nerfstudio:<dir>"""
    mix: str | None = None
    """e.g. rooms:0.5,tabletop:0.5 or rooms:0.5,scannet:<dir>:0.5 (instead of --family)"""
    scenes: int = 8
    """number of scenes (≥ 1)"""
    views: int = 4
    """views per sample (1–8)"""
    size: int = 64
    """image side in px (64–224, multiple of patch size)"""
    seed: int = 0
    """seed of the scenes, cameras and renders"""
    out: str | None = None
    """folder (default data/<family|mix>_<hash>)"""
    frames: int | None = None
    """trajectory length per scene (default 32)"""
    interval: int | None = None
    """frame interval between views (default per family)"""
    view_sampling: str = "interval"
    """interval (App. E.1: random start, fixed frame interval) or window (distinct random frames inside --window
    consecutive frames)"""
    window: int | None = None
    """frames of the window for --view-sampling window (default frames // 4 + 1: a quarter of the trajectory, 90°
    of the objects orbit)"""
    samples_per_scene: int = 1
    """samples drawn per scene"""
    patch_size: int = 8
    """the encoder's patch side the image size must be a multiple of"""
    option: tuple[str, ...] = ()
    """family option key=value (e.g. diversity=low, ceiling=false); repeatable"""


@dataclass
class Info:
    """describe and verify a dataset folder"""

    path: tyro.conf.Positional[str]
    """a dataset folder"""


@dataclass
class Export:
    """write a dataset folder in ScanNet's or nerfstudio's layout"""

    path: tyro.conf.Positional[str]
    """a dataset folder (spa_lite.data build)"""
    format: str
    """scannet | nerfstudio"""
    out: str
    """a new or empty folder"""


Command = Union[Annotated[Build, tyro.conf.subcommand("build")], Annotated[Info, tyro.conf.subcommand("info")],
                Annotated[Export, tyro.conf.subcommand("export")]]


def _option(text: str):
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise ValueError(f"option={text!r} must look like key=value (e.g. --option diversity=low)")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value  # a plain string, e.g. diversity=low


def main(argv=None) -> int:
    from spa_lite.utils.tyro_cli import parse_cli

    args, code = parse_cli(Command, argv, prog="python -m spa_lite.data", description=__doc__,
                           config=(tyro.conf.UseAppendAction,))
    if args is None:
        return code
    from spa_lite.data import build_dataset, verify
    from spa_lite.data.store import read_manifest

    try:
        if isinstance(args, Build):
            if args.family is None and args.mix is None:
                raise ValueError("family=None and mix=None; allowed: --family F or --mix F:share,...")
            path = build_dataset(family=args.family, scenes=args.scenes, views=args.views, size=args.size,
                                 seed=args.seed, out=args.out, mix=args.mix, frames=args.frames,
                                 interval=args.interval, samples_per_scene=args.samples_per_scene,
                                 patch_size=args.patch_size, view_sampling=args.view_sampling,
                                 window=args.window, **dict(_option(o) for o in args.option))
            print(path)
            return 0
        if isinstance(args, Export):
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
