"""Wall time per rollout step (render + encoder + policy, split out) at 64 and 112 px, and the
projected minutes of a full five-task evaluation (25 demos, 3 seeds, N episodes, 500 steps)
for the tiny encoder on this machine. Writes results/bench/embodied.json.

    MUJOCO_GL=egl OMP_NUM_THREADS=1 python benchmarks/bench_embodied.py [--steps 100] [--episodes 25]
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from spa_lite import load_encoder  # noqa: E402
from spa_lite.embodied.envs import PixelRenderer, frames_to_tensor, make_env, reset_env  # noqa: E402
from spa_lite.embodied.policy import BCPolicy, HistoryBuffer, PolicyConfig  # noqa: E402
from spa_lite.embodied.tasks import VC1_METAWORLD_TASKS  # noqa: E402
from spa_lite.utils.env import environment_info  # noqa: E402
from spa_lite.utils.io import atomic_write_json  # noqa: E402


def step_times(size: int, steps: int, encoder) -> dict:
    env = make_env("drawer-open")
    obs = reset_env(env, 100)
    ren = PixelRenderer(env, size, "top_cap2")
    pol = BCPolicy(PolicyConfig(in_dim=3 * encoder.embed_dim + 4)).eval()
    buf = HistoryBuffer(3)
    t = {"render": 0.0, "encoder": 0.0, "policy": 0.0, "physics": 0.0}
    ren.render(env.data)  # warm-up
    with torch.no_grad():
        for _ in range(steps):
            t0 = time.perf_counter()
            f = ren.render(env.data)
            t1 = time.perf_counter()
            e = encoder.forward_features(frames_to_tensor(f[None]))["cls"][0]
            t2 = time.perf_counter()
            x = torch.cat([buf.push(e), torch.as_tensor(obs[:4], dtype=torch.float32)])[None]
            a = pol(x)[0].numpy()
            t3 = time.perf_counter()
            obs = env.step(np.clip(a, -1, 1))[0]
            t4 = time.perf_counter()
            for k, d in zip(t, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                t[k] += d
    ren.close()
    env.close()
    ms = {f"{k}_ms": round(1e3 * v / steps, 3) for k, v in t.items()}
    ms["total_ms"] = round(sum(ms.values()), 3)
    # demo collection renders every step; features are computed in batches (measured below)
    frames = np.random.default_rng(0).integers(0, 255, (256, size, size, 3), dtype=np.uint8)
    with torch.no_grad():
        t0 = time.perf_counter()
        encoder.forward_features(frames_to_tensor(frames))
        ms["encoder_batched_ms_per_frame"] = round(1e3 * (time.perf_counter() - t0) / 256, 3)
    return ms


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--episodes", type=int, default=25, help="N episodes per (task, seed) for the projection")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(1)
    enc = load_encoder("random:tiny")
    out = {"steps": a.steps, "encoder": "random:tiny", "per_step": {}, "projection": {}}
    # BC: one epoch over 25 demos x 500 steps of [3·D + 4] inputs (VC-1 batch 256), scaled to 100 epochs
    from spa_lite.embodied.bc import BCConfig, train_bc

    x, y = torch.randn(25 * 500, 3 * enc.embed_dim + 4), torch.rand(25 * 500, 4) * 2 - 1
    t0 = time.perf_counter()
    train_bc(x, y, BCConfig(epochs=2), seed=0, progress=False)
    bc_pair_s = (time.perf_counter() - t0) / 2 * 100
    out["bc_100_epochs_25_demos_s"] = round(bc_pair_s, 1)
    for size in (64, 112):
        r = step_times(size, a.steps, enc)
        out["per_step"][f"{size}px"] = r
        tasks, demos, seeds, horizon = len(VC1_METAWORLD_TASKS), 25, 3, 500
        demo_s = tasks * demos * horizon * (r["render_ms"] + r["physics_ms"]) / 1e3
        feat_s = tasks * demos * horizon * r["encoder_batched_ms_per_frame"] / 1e3
        roll_s = tasks * seeds * a.episodes * horizon * r["total_ms"] / 1e3 / a.workers
        out["projection"][f"{size}px"] = {
            "tasks": tasks, "demos": demos, "seeds": seeds, "episodes": a.episodes, "horizon": horizon,
            "workers": a.workers, "demo_collection_min": round(demo_s / 60, 1), "demo_features_min": round(feat_s / 60, 2),
            "rollouts_min": round(roll_s / 60, 1), "bc_training_min": round(tasks * seeds * bc_pair_s / 60, 1),
            "total_min": round((demo_s + feat_s + roll_s + tasks * seeds * bc_pair_s) / 60, 1),
            "note": "rollouts assume linear speed-up over workers; BC runs in the main process (1 thread)"}
        print(size, "px", r, out["projection"][f"{size}px"])
    out["environment"] = environment_info()
    atomic_write_json("results/bench/embodied.json", out)


if __name__ == "__main__":
    main()
