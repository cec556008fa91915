#!/usr/bin/env bash
# The CUDA path of every stage end to end, in a few minutes, for anyone with an NVIDIA GPU:
#   1. a small objects dataset at 224 px (4 scenes x 4 views; MuJoCo/EGL, on the CPU),
#   2. the vit-b SPA (the paper's sizes: 224 px, 128x128x32 volume, 512 rays/view, 72 + 24 samples)
#      pre-trained for a few steps with --device cuda --bf16, its step time and peak GPU memory printed,
#   3. the camera-pose probe of that encoder with --device cuda,
#   4. behaviour cloning + rollouts with that encoder (smallest setting) with --device cuda.
#
# NOT RUN WHERE IT WAS WRITTEN: the development machine has no GPU, so this script has only been
# checked for syntax there (bash -n). The first person to run it on a GPU: please report what it printed.
#
# Needs a CUDA build of torch in .venv (environment.txt pins the CPU build, torch==2.13.0; install the
# CUDA build of the same version, e.g. with pip's --index-url for your CUDA). Exits 2 with a message when
# CUDA is not available.
#
#   bash scripts/gpu_smoke.sh [OUT]          # OUT defaults to results/gpu_smoke; STEPS=3 by default
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
OUT=${1:-results/gpu_smoke}
STEPS=${STEPS:-3}
export MUJOCO_GL=${MUJOCO_GL:-egl}

if ! "$PY" -c "import torch, sys; sys.exit(0 if torch.cuda.is_available() else 1)" 2>/dev/null; then
    "$PY" -c "import torch; print(f'torch {torch.__version__}, cuda build: {torch.version.cuda}')" >&2 || true
    echo "gpu_smoke: CUDA is not available (no GPU, no driver, or a CPU build of torch); nothing was run." >&2
    echo "gpu_smoke: install a CUDA build of torch in .venv on a machine with an NVIDIA GPU and rerun." >&2
    exit 2
fi
"$PY" -c "import torch; p = torch.cuda.get_device_properties(0); print(f'gpu_smoke: {p.name}, {p.total_memory / 2**30:.0f} GiB, torch {torch.__version__}, cuda {torch.version.cuda}')"
mkdir -p "$OUT"
t0=$(date +%s)

echo "== 1/4 data: objects, 4 scenes x 4 views at 224 px"
"$PY" -m spa_lite.data build --family objects --scenes 4 --views 4 --size 224 --seed 0 --out "$OUT/data"

echo "== 2/4 pre-training: SPA vit-b, $STEPS steps, --device cuda --bf16"
"$PY" -m spa_lite.pretrain spa-vit-b --data "$OUT/data" --out "$OUT/spa_vitb" \
    --train.steps "$STEPS" --train.batch-size 2 --train.grad-accum 1 --train.ckpt-every "$STEPS" \
    --train.device cuda --train.bf16
"$PY" - "$OUT/spa_vitb" <<'PYEOF'
import sys
import pandas as pd
m = pd.read_csv(f"{sys.argv[1]}/metrics.csv")
later = m["time_s"].iloc[1:] if len(m) > 1 else m["time_s"]  # the first step includes CUDA warm-up
print(f"gpu_smoke: {len(m)} steps, loss {m['loss'].iloc[0]:.4g} -> {m['loss'].iloc[-1]:.4g}, "
      f"step time {later.mean():.3f} s (batch 2, after the first step {m['time_s'].iloc[0]:.2f} s)")
print("gpu_smoke: compare with python -m spa_lite.study --budget paper --estimate (counted FLOPs, assumed throughput)")
PYEOF

echo "== 3/4 camera-pose probe of the vit-b encoder, --device cuda"
"$PY" -m spa_lite.probe --encoder "$OUT/spa_vitb" --data "$OUT/data" --out "$OUT/probe" \
    --seeds 1 --epochs 2 --n-boot 200 --device cuda --quiet

echo "== 4/4 embodied: BC + rollouts with the vit-b encoder (reach, 1 demo, 1 episode), --device cuda"
"$PY" -m spa_lite.embodied --encoder "$OUT/spa_vitb" --budget smoke --no-ceiling --tasks reach --demos 1 \
    --episodes 1 --seeds 100 --epochs 1 --horizon 60 --workers 1 --size 224 --n-boot 200 \
    --demo-root "$OUT/demos" --out "$OUT/embodied" --device cuda

echo "gpu_smoke: all four stages ran on CUDA in $(( $(date +%s) - t0 )) s; results under $OUT"
