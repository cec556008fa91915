"""The measurements behind the pre-trainer's defaults (issue 9): short SPA runs of named arms, each
scored by the held-out report with its controls (spa_lite.train.heldout).

    OMP_NUM_THREADS=1 .venv/bin/python scripts/screen_pretrain.py --arms base cameras kfv --steps 300 \
        --train data/mix_27ad451f58 --heldout data/heldout_mix32_seed1 --out results/p9 --seeds 0

Every arm is a set of config overrides on the ``tiny`` SPA preset: a name from ``ARMS`` below, or an
inline arm ``name:key=value,key=value`` (e.g. ``"mae_init:init_from=RUN,layer_decay=0.8"``; values
are JSON where they parse); ``--set k=v`` adds overrides to every arm. Runs resume (pretrain.run), reports are cached per run, and the table
``<out>/screen.csv`` / ``screen.txt`` gains one row per (arm, variant or difference). Held-out data
should be scenes the runs never saw (a dataset built with another seed), scored whole.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pandas as pd

ARMS: dict[str, dict] = {
    "base": {},  # the current defaults (SH gain on DC only)
    "sh_all": {"sh_scale_terms": "all"},  # the earlier SH gain on every term
    "cameras": {"bounds_mode": "cameras"},  # leak-free box and ray scale
    "kfv": {"key_from_values": True},  # image-dependent attention logits
    "cameras_kfv": {"bounds_mode": "cameras", "key_from_values": True},
    "field": {"free_space_loss": "truncated", "sdf_threshold_voxels": 1.0},  # a distance field in front
    "field_eik": {"free_space_loss": "truncated", "sdf_threshold_voxels": 1.0, "lambda_eikonal": 0.1},
    "cameras_field": {"bounds_mode": "cameras", "free_space_loss": "truncated", "sdf_threshold_voxels": 1.0},
    "sharp": {"init_inv_s": 64.0},
    "rgb": {"feature_source": "rgb"},  # raw pixels as features: what the volume + renderer can carry
    "cameras_rgb": {"bounds_mode": "cameras", "feature_source": "rgb"},
}


def parse_value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def main(argv: list[str] | None = None) -> int:
    from spa_lite.data import load_dataset
    from spa_lite.pretrain import run
    from spa_lite.train.heldout import format_summary, heldout_report

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--arms", nargs="+", default=["base"], help=f"arms to run, from {sorted(ARMS)}")
    ap.add_argument("--train", required=True, help="training dataset folder")
    ap.add_argument("--heldout", required=True, help="held-out dataset folder (scored whole)")
    ap.add_argument("--out", required=True, help="results folder")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--batch-size", type=int, default=2)
    ap.add_argument("--max-samples", type=int, default=None, help="held-out samples to score (default all)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override for every arm")
    ap.add_argument("--compare", nargs="+", default=[], metavar="ARM_DIR",
                    help="report folders (<out>/reports/<arm>) to pair every arm against: paired trained − "
                         "reference differences on the same held-out views, in <out>/compare.csv")
    args = ap.parse_args(argv)
    arms: dict[str, dict] = {}
    for spec in args.arms:
        name, sep, rest = spec.partition(":")
        if not sep:
            if name not in ARMS:
                ap.error(f"--arms {name!r} is not defined; choose from {sorted(ARMS)} or give name:key=value,...")
            arms[name] = ARMS[name]
            continue
        over = {}
        for kv in rest.split(","):
            k, eq, v = kv.partition("=")
            if not eq:
                ap.error(f"--arms {spec!r}: {kv!r} must be key=value")
            over[k] = parse_value(v)
        arms[name] = over
    common = {}
    for kv in args.set:
        k, sep, v = kv.partition("=")
        if not sep:
            ap.error(f"--set {kv!r} must be KEY=VALUE")
        common[k] = parse_value(v)
    out = Path(args.out)
    heldout = load_dataset(args.heldout)
    rows = []
    for arm, arm_over in arms.items():
        runs = []
        for seed in args.seeds:
            over = {**arm_over, **common}
            runs.append(run("spa", "tiny", data=args.train, out=out / "runs" / f"{arm}_s{seed}", steps=args.steps,
                            seed=seed, batch_size=args.batch_size, if_changed="restart", **over))
        summary = heldout_report(runs, heldout, out=out / "reports" / arm, max_samples=args.max_samples)
        table = format_summary(summary)
        table.insert(0, "arm", arm)
        rows.append(table.rename_axis("row").reset_index())
        print(f"== {arm} ({len(runs)} runs, {summary['n_scenes']} held-out scenes)\n{table.to_string()}", flush=True)
    df = pd.concat(rows, ignore_index=True)
    if args.compare:
        from spa_lite.train.heldout import compare

        comp = []
        for ref in args.compare:
            ref_rec = pd.read_csv(Path(ref) / "heldout_records.csv")
            for arm in arms:
                rec = pd.read_csv(out / "reports" / arm / "heldout_records.csv")
                for variant in ("trained", "trained_novel"):
                    for metric, d in compare(rec, ref_rec, arm, Path(ref).name, variant=variant).items():
                        comp.append({"arm": arm, "reference": str(ref), "variant": variant, "metric": metric, **d})
                        print(f"{variant:14s} {metric:14s} {d['verdict']}", flush=True)
        from spa_lite.utils.io import atomic_write_csv

        atomic_write_csv(out / "compare.csv", pd.DataFrame(comp))
    prev = out / "screen.csv"
    if prev.is_file():  # keep earlier arms' rows, replace the ones rerun now
        old = pd.read_csv(prev)
        df = pd.concat([old[~old["arm"].isin(list(arms))], df], ignore_index=True)
    from spa_lite.utils.io import atomic_write_csv, atomic_write_text

    atomic_write_csv(prev, df)
    atomic_write_text(out / "screen.txt", df.to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
