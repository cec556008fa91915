"""What evaluating one encoder costs on each benchmark: frames encoded × FLOPs per frame → GPU time.

The frames are counted from each benchmark's own budget definitions (demos × horizon to embed the
demonstrations, and per evaluation seeds × episodes × horizon rollout steps, each encoding a frame;
a budget that evaluates every N epochs and keeps the maximum repeats the rollouts), so every episode is
counted at its full horizon: an upper bound, since a success ends an episode early. The FLOPs are one
frozen forward of the encoder at its family's input size, counted by ``torch.utils.flop_counter`` on
the meta device (matmuls and convolutions: a lower bound on the work). GPU time is
FLOPs / (dense bf16 peak × MFU) with :data:`spa_lite.gpu_cost.GPU_PEAK` and ``DEFAULT_MFU``: a projection,
never a measurement, and only the encoder's share (simulation, rendering and policy training run on
CPUs and are not in it).

    python -m spa_lite.eval_cost            # rewrites docs/encoder_costs.md (generated; do not edit)
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from spa_lite.gpu_cost import DEFAULT_MFU, GPU_PEAK
from spa_lite.utils.paths import REPO_ROOT

DOC = REPO_ROOT / "docs" / "encoder_costs.md"
SPECS = ("timm:vit_small_patch16_224", "timm:vit_base_patch16_224", "timm:vit_large_patch16_224", "timm:resnet50")


@dataclass(frozen=True)
class Frames:
    benchmark: str
    budget: str
    demo_frames: int  # embedded once (cached per encoder)
    rollout_frames: int  # encoded while acting, every evaluation

    @property
    def total(self) -> int:
        return self.demo_frames + self.rollout_frames


def _evals(epochs: int | None, eval_every: int | None) -> int:
    return max(1, (epochs or 1) // eval_every) if eval_every else 1


def benchmark_frames(budget: str) -> list[Frames]:
    """Frames one encoder is run on, per benchmark, at ``budget`` (``default`` or ``paper``)."""
    from spa_lite.embodied.adroit_eval import ADROIT_BUDGETS, AdroitEvalConfig
    from spa_lite.embodied.cortexbench_eval import config_from_budget
    from spa_lite.embodied.diffusion import DPEvalConfig, get_dp_budget
    from spa_lite.embodied.dmc_eval import DMC_BUDGETS, DMCEvalConfig
    from spa_lite.embodied.kitchen_eval import KitchenEvalConfig
    from spa_lite.embodied.runner import EmbodiedConfig
    from spa_lite.embodied.trifinger_eval import TRIFINGER_BUDGETS, TriFingerEvalConfig

    out = []
    mw = EmbodiedConfig.from_budget(budget, tasks="vc1")
    out.append(Frames("Meta-World BC (VC-1's 5 tasks)", budget, len(mw.tasks) * mw.demos * mw.horizon,
                      len(mw.tasks) * len(mw.seeds) * mw.episodes * mw.horizon * _evals(mw.epochs, mw.eval_every)))
    for label, cls, budgets in (("DMControl BC (5 tasks)", DMCEvalConfig, DMC_BUDGETS),
                                ("Adroit BC", AdroitEvalConfig, ADROIT_BUDGETS),
                                ("TriFinger BC (2 tasks)", TriFingerEvalConfig, TRIFINGER_BUDGETS)):
        c = config_from_budget(cls, budgets, budget, encoder="random:tiny")
        demo = sum(c.demos * c.horizon_for(t) for t in c.tasks)
        roll = sum(len(c.seeds) * c.episodes * c.horizon_for(t) * _evals(c.epochs_for(t), c.eval_every_for(t))
                   for t in c.tasks)
        out.append(Frames(label, budget, demo, roll))
    k = KitchenEvalConfig.from_budget(budget, encoder="random:tiny")
    kv = len(k.views)
    out.append(Frames("Franka Kitchen BC (5 tasks x 2 views)", budget,
                      kv * sum(k.demos * k.horizon_of(t) for t in k.tasks),
                      kv * sum(len(k.seeds) * k.episodes * k.horizon_of(t) * _evals(k.steps, k.eval_every)
                               for t in k.tasks)))
    b = get_dp_budget(budget)
    dp = DPEvalConfig(encoder="random:tiny", **{kk: v for kk, v in b.config().items() if kk not in ("epochs", "network")})
    out.append(Frames(f"Meta-World Diffusion Policy ({len(dp.tasks)} tasks)", budget,
                      len(dp.tasks) * dp.demos * dp.horizon, len(dp.tasks) * len(dp.seeds) * dp.episodes * dp.horizon))
    return out


def probe_frames() -> list[Frames]:
    """The probes' images (notebook 02's defaults: the pose probe's and the dense probes' datasets)."""
    from spa_lite.sweep_grid import notebook_defaults

    d = notebook_defaults(REPO_ROOT / "notebooks" / "02_camera_pose_probe.ipynb")
    out = [Frames("pose probe (notebook 02)", "default", d["scenes"] * d["views"], 0)]
    if d.get("dense_scenes"):
        out.append(Frames("dense depth / normal probes (notebook 02)", "default", d["dense_scenes"] * d["views"], 0))
    return out


def encoder_flops(spec: str) -> tuple[float, int]:
    """FLOPs of one frozen forward of ``spec`` at its family's input size, and that size (meta device)."""
    from torch.utils.flop_counter import FlopCounterMode

    from spa_lite.model.registry import load_encoder

    with torch.device("meta"):
        enc = load_encoder(spec)
    size = int(enc.config.img_size)
    x = torch.rand(1, 3, size, size, device="meta")
    counter = FlopCounterMode(display=False)
    with counter, torch.no_grad():
        enc.forward_features(x)
    return float(counter.get_total_flops()), size


def cost_rows(specs=SPECS, budgets=("default", "paper"), gpu: str = "h100", mfu: float = DEFAULT_MFU) -> list[dict]:
    frames = probe_frames() + [f for b in budgets for f in benchmark_frames(b)]
    rows = []
    for spec in specs:
        flops, size = encoder_flops(spec)
        for f in frames:
            seconds = f.total * flops / (GPU_PEAK[gpu] * mfu)
            rows.append({"encoder": spec, "px": size, "GFLOP/frame": flops / 1e9, "benchmark": f.benchmark,
                         "budget": f.budget, "frames": f.total, f"{gpu} minutes (projected)": seconds / 60})
    return rows


def write_doc(path: str | Path = DOC) -> Path:
    import pandas as pd

    from spa_lite.utils.io import atomic_write_text
    from spa_lite.utils.markdown import md_table

    df = pd.DataFrame(cost_rows())
    gpu_col = [c for c in df.columns if c.endswith("(projected)")][0]
    per_enc = df.drop_duplicates("encoder")[["encoder", "px", "GFLOP/frame"]]
    frames = df.drop_duplicates(["benchmark", "budget"])[["benchmark", "budget", "frames"]]
    wide = df.pivot_table(index=["benchmark", "budget"], columns="encoder", values=gpu_col, sort=False)
    wide = wide[[s for s in SPECS if s in wide.columns]].map(lambda v: f"{v:.3g}").reset_index()
    text = "\n".join([
        "# What evaluating an encoder costs (projected)",
        "",
        "Generated by `python -m spa_lite.eval_cost` from the benchmarks' budget definitions and FLOPs counted",
        "by `torch.utils.flop_counter`; do not edit (`tests/test_eval_cost.py` regenerates it and compares).",
        "",
        f"**Projected, not measured**: frames × FLOPs / (H100 dense bf16 peak {GPU_PEAK['h100'] / 1e12:.0f} TFLOP/s",
        f"× MFU {DEFAULT_MFU:.0%}). Encoder compute only: simulation, rendering and policy training run on CPU cores",
        "and dominate the wall time of every embodied benchmark here. Every episode is counted at its full horizon",
        "(an upper bound); the demonstrations are embedded once per encoder and cached.",
        "",
        "## FLOPs of one frozen forward",
        "",
        md_table(per_enc.assign(**{"GFLOP/frame": per_enc["GFLOP/frame"].map(lambda v: f"{v:.3g}")}), index=False),
        "",
        "## Frames encoded per benchmark (one encoder)",
        "",
        md_table(frames, index=False),
        "",
        "## H100 minutes per benchmark (projected, encoder forward only)",
        "",
        md_table(wide, index=False),
        "",
    ])
    atomic_write_text(path, text)
    return Path(path)


def main(argv=None) -> int:
    print(write_doc())
    return 0


__all__ = ["Frames", "benchmark_frames", "probe_frames", "encoder_flops", "cost_rows", "write_doc", "DOC", "SPECS"]

if __name__ == "__main__":
    raise SystemExit(main())
