"""The kit's ViT against timm's VisionTransformer with the same weights, on this CPU.

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/bench_timm_vit.py [--repeats 20]

Both networks are the same (``spa_lite.model.timm_keys``: features equal, bit for bit); this times a
frozen forward (``torch.no_grad``) and a training step (forward + backward) at the kit's ``tiny`` preset
(64 px) and at ViT-B (224 px), batch 8, median of ``--repeats`` runs after warm-up. It is the measurement
behind keeping the kit's module for pre-training (MAE masking, mask token, sin-cos positions at any grid)
and timm for the external families. Prints a table; writes ``results/bench/timm_vit.json``.
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch

from spa_lite.model.encoder import build_encoder
from spa_lite.model.timm_keys import timm_vit
from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_json

ROOT = Path(__file__).resolve().parents[1]


def _time(fn, repeats: int) -> float:
    for _ in range(3):
        fn()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--out", default=str(ROOT / "results" / "bench" / "timm_vit.json"))
    a = ap.parse_args()
    rows = []
    for preset in ("tiny", "vit-b"):
        ours = build_encoder(preset, seed=0).eval()
        theirs = timm_vit(ours)
        size = ours.config.img_size
        x = torch.rand(a.batch, 3, size, size)
        xn = ours.normalize(x)
        for mode in ("frozen forward", "train step"):
            if mode == "frozen forward":
                def f_ours():
                    with torch.no_grad():
                        ours.forward_features(x)

                def f_timm():
                    with torch.no_grad():
                        theirs.forward_features(xn)
            else:
                for m in (ours, theirs):
                    m.train()
                    for p in m.parameters():
                        p.requires_grad_(True)

                def f_ours():
                    ours.forward_features(x)["patch_tokens"].square().mean().backward()

                def f_timm():
                    theirs.forward_features(xn).square().mean().backward()
            reps = a.repeats if preset == "tiny" else max(3, a.repeats // 4)
            t_ours, t_timm = _time(f_ours, reps), _time(f_timm, reps)
            rows.append({"preset": preset, "px": size, "batch": a.batch, "mode": mode, "kit_s": round(t_ours, 4),
                         "timm_s": round(t_timm, 4), "timm_over_kit": round(t_timm / t_ours, 3)})
            print(f"{preset:6s} {size:4d}px {mode:15s} kit {t_ours * 1e3:8.1f} ms  timm {t_timm * 1e3:8.1f} ms  "
                  f"timm/kit {t_timm / t_ours:.2f}", flush=True)
    atomic_write_json(a.out, {"rows": rows, "threads": torch.get_num_threads(), "environment": environment_info()})


if __name__ == "__main__":
    main()
