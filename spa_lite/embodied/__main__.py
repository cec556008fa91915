"""CLI: ``python -m spa_lite.embodied --encoder RUN --tasks vc1 --demos 25 --episodes 25
--seeds 100,200,300 --out OUT``. Resumable per (task, seed); writes OUT/results.csv and
OUT/result.json. ``MUJOCO_GL`` defaults to ``egl`` (headless) when unset."""
from __future__ import annotations

import argparse
import os
import sys


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from spa_lite.embodied.runner import EmbodiedConfig, run_embodied
    from spa_lite.embodied.results import success_table

    ap = argparse.ArgumentParser(prog="python -m spa_lite.embodied", description=__doc__)
    ap.add_argument("--encoder", default="random:tiny", help="run folder, checkpoint or random:<preset>[:<seed>]")
    ap.add_argument("--method", default=None, help="name in the results (default: from --encoder)")
    ap.add_argument("--tasks", default="vc1", help="comma-separated Meta-World tasks; 'vc1' = the paper's five")
    ap.add_argument("--demos", type=int, default=25, help="expert demonstrations per task")
    ap.add_argument("--episodes", type=int, default=25, help="evaluation episodes per (task, seed)")
    ap.add_argument("--seeds", default="100,200,300", help="training seeds, comma-separated")
    ap.add_argument("--epochs", type=int, default=100, help="BC epochs")
    ap.add_argument("--horizon", type=int, default=500, help="steps per episode (<= 500)")
    ap.add_argument("--size", type=int, default=None, help="render size in px (default: encoder's img_size)")
    ap.add_argument("--camera", default="top_cap2", help="camera name")
    ap.add_argument("--obs-mode", default="pixels", help="pixels | state (privileged-state sanity check)")
    ap.add_argument("--history", type=int, default=3, help="frame history (flare fusion)")
    ap.add_argument("--no-proprio", action="store_true", help="do not append obs[:4]")
    ap.add_argument("--success", default="final", help="final (VC-1) | any")
    ap.add_argument("--eval-every", type=int, default=0, help="also evaluate every N epochs (VC-1: 5)")
    ap.add_argument("--score", default="last", help="last | max (running max over evaluations)")
    ap.add_argument("--workers", type=int, default=2, help="rollout processes")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--demo-root", default="data/demos", help="demonstration cache folder")
    a = ap.parse_args(argv)
    try:
        cfg = EmbodiedConfig(encoder=a.encoder, method=a.method, tasks=a.tasks, demos=a.demos, episodes=a.episodes,
                             seeds=a.seeds, epochs=a.epochs, horizon=a.horizon, size=a.size, camera=a.camera,
                             obs_mode=a.obs_mode, history=a.history, proprio=not a.no_proprio, success=a.success,
                             eval_every=a.eval_every, score=a.score, workers=a.workers)
        df = run_embodied(cfg, a.out, demo_root=a.demo_root)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(success_table(df).to_string())
    return 0


if __name__ == "__main__":
    sys.exit(main())
