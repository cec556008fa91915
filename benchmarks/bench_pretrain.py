"""Pre-training step time and peak memory: SPA and MAE at the ``tiny`` and ``vit-b`` presets.

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/bench_pretrain.py            # all cases
    .venv/bin/python benchmarks/bench_pretrain.py --cases tiny:spa:2:4:6 vit-b:mae:1:2:2

A case is ``preset:method:batch:views:steps[:key=value,key=value]`` (optional config overrides,
e.g. ``vit-b:spa:1:2:2:grid_x=64,grid_y=64,grid_z=16,semantic_dim=64`` for the ViT-B encoder
with a smaller volume than the paper's 128×128×32 × 1280-channel semantics). Each case runs in its own process (so its
peak RSS is its own) through the real loop (:func:`spa_lite.pretrain.run`: augmentation,
forward, backward, clipping, AdamW, OneCycle, EMA, checkpoint at the end) on in-memory
synthetic rooms at the preset's image size (64 px tiny, 224 px vit-b). The step time is
the median of the logged ``time_s`` without the first (warm-up) step; ``cpu_s`` (process
CPU time, all threads) is reported beside it because it hardly depends on the machine's load. On a GPU the CUDA
peak allocation is reported too. Writes ``results/bench/pretrain.json`` with the
environment. On a shared machine the numbers are an upper bound: say how loaded it was.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CASES = ["tiny:spa:2:4:8", "tiny:mae:2:4:8", "vit-b:mae:1:2:3",
                 "vit-b:spa:1:2:2:grid_x=64,grid_y=64,grid_z=16,semantic_dim=64", "vit-b:spa:1:2:2"]


def run_case(spec: str, device: str) -> dict:
    import torch
    from torch.utils.data import Dataset

    from spa_lite.model.encoder import ENCODER_PRESETS
    from spa_lite.pretrain import run
    from spa_lite.train.synthetic import SyntheticRooms
    import pandas as pd

    preset, method, batch, views, steps, *rest = spec.split(":")
    batch, views, steps = int(batch), int(views), int(steps)
    overrides = {}
    for kv in (rest[0].split(",") if rest and rest[0] else []):
        k, _, v = kv.partition("=")
        overrides[k] = json.loads(v)
    size = ENCODER_PRESETS[preset]["img_size"]
    rooms = SyntheticRooms(scenes=max(2, batch), views=views, size=size, seed=0)

    class InMemory(Dataset):
        def __init__(self, items):
            self.items = items

        def __len__(self):
            return len(self.items)

        def __getitem__(self, i):
            return self.items[i]

    data = InMemory([rooms[i] for i in range(len(rooms))])
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="spa_bench_") as tmp:
        out = run(method=method, preset=preset, data=data, out=Path(tmp) / "run", steps=steps, batch_size=batch,
                  grad_accum=1, ckpt_every=steps, device=device, progress=False, **overrides)
        df = pd.read_csv(out / "metrics.csv")
    times = df["time_s"].tolist()[1:] or df["time_s"].tolist()
    cpu = df["cpu_s"].tolist()[1:] or df["cpu_s"].tolist()
    res = {"case": spec, "overrides": overrides, "preset": preset, "method": method, "batch": batch, "views": views, "size": size,
           "steps": steps, "step_s_median": statistics.median(times), "step_s_min": min(times),
           "cpu_s_per_step_median": statistics.median(cpu),
           "images_per_s": batch * views / statistics.median(times),
           "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
           "wall_s": time.perf_counter() - t0, "torch_threads": torch.get_num_threads(),
           "final_loss": float(df["loss"].iloc[-1])}
    if torch.cuda.is_available() and device != "cpu":
        res["cuda_max_memory_gb"] = torch.cuda.max_memory_allocated() / 2**30
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=DEFAULT_CASES, help="preset:method:batch:views:steps")
    ap.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    ap.add_argument("--timeout", type=int, default=1800, help="seconds per case")
    ap.add_argument("--out", default=str(ROOT / "results" / "bench" / "pretrain.json"))
    ap.add_argument("--_child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args._child:
        print("RESULT " + json.dumps(run_case(args._child, args.device)), flush=True)
        return
    from spa_lite.utils.env import environment_info
    from spa_lite.utils.io import atomic_write_json

    rows = []
    load = os.getloadavg()
    for spec in args.cases:
        cmd = [sys.executable, __file__, "--_child", spec, "--device", args.device]
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout)
            line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
            row = json.loads(line[-1][7:]) if line else {"case": spec, "error": p.stderr[-2000:]}
        except subprocess.TimeoutExpired:
            row = {"case": spec, "error": f"timeout after {args.timeout}s"}
        rows.append(row)
        if "error" in row:
            print(f"{spec:22s} ERROR {row['error'][-300:]}")
        else:
            extra = f"  cuda {row['cuda_max_memory_gb']:.2f} GB" if "cuda_max_memory_gb" in row else ""
            print(f"{spec:22s} {row['step_s_median']:8.3f} s/step (CPU {row['cpu_s_per_step_median']:.3f} s)  "
                  f"{row['images_per_s']:7.2f} img/s  "
                  f"peak RSS {row['peak_rss_gb']:.2f} GB{extra}", flush=True)
    atomic_write_json(args.out, {"cases": rows, "loadavg_before": load, "loadavg_after": os.getloadavg(),
                                 "environment": environment_info()})
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
