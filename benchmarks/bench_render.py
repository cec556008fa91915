"""Renderer throughput and the paper's efficiency claim (Sec. 2.3), measured side by side in one run.

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/bench_render.py [--repeats 3] [--skip-paper-grid]

1. NeuS renderer rays/s (training: forward + backward incl. eikonal; and no-grad render) on the
   tiny volumes (32×32×16; 27 SH + 16 semantic channels), 48 + 16 samples per ray, with the SDF
   gradient computed analytically (shared-corner sampling: the fused kernel of ``spa_lite.kernels``
   and its PyTorch fallback) vs by autograd through stock ``grid_sample`` (double backward).
2. Decoding: "cnn" = the paper's shallow 3D CNN over the whole volume, then trilinear sampling of
   its outputs; "mlp" = Ponder's trilinear sampling of the volume features, then a pointwise MLP
   (same hidden width) per sample point. Same sample points, same output channels
   (1 SDF + 27 SH + C semantic), forward + backward, at the tiny grid and the paper's 128×128×32.

Prints a table and writes ``results/bench/render.json`` with the parameters and environment.
Times are medians over ``--repeats`` after one warm-up: wall time and the process's CPU time
(the steadier number on a shared machine; divide by the thread count for an idle-machine estimate).
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch
import torch.nn as nn

from spa_lite import kernels
from spa_lite.losses import eikonal_loss
from spa_lite.model.heads import VolumeHeads
from spa_lite.render.grid import sample_volume
from spa_lite.render.neus import RenderConfig, render_rays
from spa_lite.render.rays import rays_from_pixels
from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_json

ROOT = Path(__file__).resolve().parents[1]


def timed(fn, repeats: int) -> float:
    """Median wall seconds; the process CPU seconds of the same calls go to ``CPU_SECONDS`` (on a
    shared machine CPU time / threads is the steadier number)."""
    fn()
    ts, cs = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    CPU_SECONDS.append(statistics.median(cs))
    return statistics.median(ts)


CPU_SECONDS: list[float] = []


def bench_renderer(repeats: int, n_rays: int, grid=(32, 32, 16), sem=16) -> list[dict]:
    g = torch.Generator().manual_seed(0)
    x, y, z = torch.meshgrid(*[torch.linspace(-1, 1, n) for n in grid], indexing="ij")
    sdf = ((x * x + y * y + z * z).sqrt() - 0.5)[None, None].clone().requires_grad_(True)
    sh = (0.1 * torch.randn(1, 27, *grid, generator=g)).requires_grad_(True)
    semv = (0.1 * torch.randn(1, sem, *grid, generator=g)).requires_grad_(True)
    bounds = torch.tensor([[[-1.0] * 3, [1.0] * 3]])
    side = int(n_rays ** 0.5)
    K = torch.tensor([[[[side, 0, side / 2], [0, side, side / 2], [0, 0, 1.0]]]])
    c2w = torch.eye(4)
    c2w[2, 3] = -2.5
    rays = rays_from_pixels(torch.arange(side * side)[None, None], side, K, c2w[None, None],
                            torch.ones(1, 1, side, side), bounds)
    rows = []
    # analytic ∇s: shared-corner sampling, fused C++ kernel ("auto" when built) or its PyTorch gather
    # ("off"); autograd ∇s: stock grid_sample with double backward
    for mode, kmode in (("analytic", "auto"), ("analytic", "off"), ("autograd", "off")):
        cfg = RenderConfig(n_samples=48, n_importance=16, sdf_gradient=mode)

        def train_step():
            out = render_rays(sdf, sh, semv, bounds, rays, torch.tensor(50.0), cfg, need_grad=True)
            loss = out["rgb"].mean() + out["depth"].mean() + out["semantic"].mean() \
                + eikonal_loss(out["sdf_grad"], rays.hit)
            loss.backward()

        with kernels.forced_mode(kmode):
            used = kernels.use_kernels(sdf)
            dt = timed(train_step, repeats)
        rows.append(dict(part="renderer", what=f"train fwd+bwd, sdf_gradient={mode}, kernels={used}",
                         rays=rays.num_rays, samples=64, seconds=dt, cpu_seconds=CPU_SECONDS[-1],
                         rays_per_s=rays.num_rays / dt))
    with torch.no_grad():
        cfg = RenderConfig(n_samples=48, n_importance=16)
        dt = timed(lambda: render_rays(sdf, sh, semv, bounds, rays, torch.tensor(50.0), cfg, need_grad=False), repeats)
    rows.append(dict(part="renderer", what="render no-grad", rays=rays.num_rays, samples=64, seconds=dt,
                     cpu_seconds=CPU_SECONDS[-1], rays_per_s=rays.num_rays / dt))
    return rows


def bench_decoders(repeats: int, grid, dim: int, hidden: int, sem: int, n_points: int) -> list[dict]:
    g = torch.Generator().manual_seed(0)
    vol = torch.randn(1, dim, *grid, generator=g).requires_grad_(True)
    bounds = torch.tensor([[[-1.0] * 3, [1.0] * 3]])
    pts = torch.rand(1, n_points, 3, generator=g) * 2 - 1
    out_ch = 1 + 27 + sem
    heads = VolumeHeads(dim, hidden, l_max=2, semantic_dim=sem)
    mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, out_ch))

    def cnn():
        o = heads(vol)
        y = sample_volume(torch.cat([o["sdf"], o["sh"], o["semantic"]], 1), pts, bounds)  # [1, P, out]
        y.square().mean().backward()

    def pointwise():
        y = mlp(sample_volume(vol, pts, bounds))  # [1, P, out]
        y.square().mean().backward()

    rows = []
    for name, fn in (("cnn (paper)", cnn), ("pointwise mlp (Ponder)", pointwise)):
        dt = timed(fn, repeats)
        rows.append(dict(part="decoder", what=name, grid="x".join(map(str, grid)), dim=dim, hidden=hidden,
                         out_channels=out_ch, points=n_points, seconds=dt, cpu_seconds=CPU_SECONDS[-1]))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rays", type=int, default=1536, help="rays of the renderer benchmark (2 × 3 views × 256)")
    ap.add_argument("--skip-paper-grid", action="store_true", help="only the tiny grid in the decoder comparison")
    ap.add_argument("--out", default=str(ROOT / "results" / "bench" / "render.json"))
    args = ap.parse_args()
    rows = bench_renderer(args.repeats, args.rays)
    cases = [((32, 32, 16), 32, 32, 16, 98304), ((32, 32, 16), 32, 32, 16, 393216)]
    if not args.skip_paper_grid:
        cases += [((128, 128, 32), 64, 64, 16, 98304), ((128, 128, 32), 64, 64, 16, 393216)]
    for grid, dim, hidden, sem, n in cases:
        rows += bench_decoders(args.repeats, grid, dim, hidden, sem, n)
    for r in rows:
        extra = f"{r['rays_per_s']:9.0f} rays/s" if "rays_per_s" in r else f"grid {r['grid']:>10} points {r['points']:7d}"
        print(f"{r['part']:9s} {r['what']:56s} {r['seconds'] * 1000:9.1f} ms (cpu {r['cpu_seconds'] * 1000:8.1f} ms)  {extra}")
    atomic_write_json(args.out, {"params": vars(args), "torch_threads": torch.get_num_threads(), "rows": rows,
                                 "environment": environment_info()})
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
