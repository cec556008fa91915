"""CLI: ``python -m spa_lite.probe --encoder RUN --data DIR --seeds 3 --epochs 100 --out OUT``.

``--encoder`` may be repeated or comma-separated to compare encoders in one call (one
folder per encoder under OUT, plus OUT/summary.csv); a single encoder writes
OUT/result.json and OUT/pairs.csv directly. Reruns skip finished seeds.
"""
from __future__ import annotations

import argparse
import sys

from spa_lite.probe.features import POOLINGS
from spa_lite.probe.run import format_table, run_probe, run_probes
from spa_lite.probe.train import ProbeConfig


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m spa_lite.probe", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--encoder", action="append", required=True,
                   help="run folder, checkpoint file or random:<preset>[:<seed>]; repeat or comma-separate")
    p.add_argument("--data", required=True, help="dataset folder from spa_lite.data.build_dataset (train/val splits)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seeds", type=int, default=3, help="number of probe seeds (default 3, as the paper)")
    p.add_argument("--seed", type=int, default=0, help="first probe seed")
    p.add_argument("--epochs", type=int, default=100, help="probe epochs (paper: 100)")
    p.add_argument("--batch-size", type=int, default=64, help="pairs per step")
    p.add_argument("--lr", type=float, default=1e-3, help="OneCycle max learning rate (paper: 1e-3)")
    p.add_argument("--pooling", default="cls", help=f"feature pooling, one of {list(POOLINGS)} (paper: cls)")
    p.add_argument("--image-size", type=int, default=None, help="resize views to this side before encoding")
    p.add_argument("--translation-norm", default="mean", help="mean (divide by train mean |t|) or none")
    p.add_argument("--no-cache", action="store_true", help="do not read or write the feature cache")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p.parse_args(argv)


def main(argv=None) -> int:
    a = parse_args(argv)
    encoders = [e.strip() for arg in a.encoder for e in arg.split(",") if e.strip()]
    try:
        cfg = ProbeConfig(epochs=a.epochs, batch_size=a.batch_size, lr=a.lr)
        kw = dict(seeds=a.seeds, seed=a.seed, cfg=cfg, pooling=a.pooling, image_size=a.image_size,
                  translation_norm=a.translation_norm, progress=not a.quiet)
        if a.no_cache:
            kw["cache_dir"] = None
        if len(encoders) == 1:
            results = [run_probe(encoders[0], a.data, a.out, **kw)]
        else:
            results = run_probes(encoders, a.data, a.out, **kw)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(format_table(results).to_string())
    return 0


if __name__ == "__main__":
    sys.exit(main())
