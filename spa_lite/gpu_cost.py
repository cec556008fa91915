"""GPU-hours of a pre-training point from counted FLOPs (no GPU was available to time one).

The ``paper`` budget of the study pre-trains the ViT-B SPA at the paper's sizes (224 px,
128×128×32 volume, 72 + 24 samples per ray, 512 rays per view; App. E) on a CUDA machine with
bf16 autocast. Its cost per point is estimated here, not measured:

1. :func:`count_step_flops` runs **one forward + backward** of the method's training model
   (``spa_lite.pretrain.build_model`` at the preset, as the trainer builds it) on a synthetic
   batch under :class:`torch.utils.flop_counter.FlopCounterMode`, on CPU in float32. The counter
   counts matrix products and convolutions (``mm``/``addmm``/``bmm``/``convolution``/attention,
   forward and backward); it does **not** count ``grid_sample`` (the deformable attention's and
   the renderer's trilinear look-ups), element-wise ops, norms or reductions. For SPA those are a
   real share of the time (memory-bound), so the counted FLOPs are a lower bound on the work.
2. The count is per sample (it is linear in the batch: ``tests/test_study.py`` checks that two
   samples count twice one), so a CPU count at ``batch_size=1`` scales to the trainer's batch.
3. :func:`gpu_hours` turns FLOPs into hours with an **assumed sustained throughput**: a stated
   fraction (``mfu``, model-FLOPs utilisation) of a GPU's dense bf16 peak (:data:`GPU_PEAK`).
   The default ``mfu = 0.3`` is what a well-fed ViT-B reaches with bf16 autocast; SPA's
   memory-bound volume and rendering make it optimistic, which partly cancels the uncounted ops
   of point 1 — read the estimate as ±2×, and replace it by a measured step time
   (``benchmarks``/``scripts/gpu_smoke.sh`` print one) as soon as a GPU is at hand.

    hours = flops_per_sample × batch_size × grad_accum × steps / (peak × mfu) / 3600
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import torch

from spa_lite.utils.validate import check_choice, check_range

# Dense bf16 tensor-core peaks (no sparsity), FLOP/s, from the vendors' data sheets.
GPU_PEAK: dict[str, float] = {"a100": 312e12, "h100": 989e12}
DEFAULT_MFU = 0.3  # assumed sustained share of the peak (see the module doc)


@dataclass
class FlopCount:
    """One counted forward + backward of a training model."""

    method: str  # spa | mae
    preset: str  # encoder / model / train preset
    batch_size: int  # samples in the counted batch
    views: int  # views per sample
    size: int  # image side in px
    total: int  # counted FLOPs of the batch (forward + backward)
    by_op: dict[str, int]  # counted FLOPs per operator (mm, addmm, bmm, convolution, ..., forward and backward)
    seconds: float  # wall time of the counted pass on this machine (CPU)
    device: str  # where it was counted

    @property
    def per_sample(self) -> float:
        return self.total / self.batch_size

    def as_dict(self) -> dict:
        return {**dataclasses.asdict(self), "per_sample": self.per_sample}


def synthetic_batch(batch_size: int, views: int, size: int, seed: int = 0) -> dict[str, Any]:
    """A collated batch of :class:`spa_lite.train.synthetic.SyntheticRooms` samples (the contract dict)."""
    from torch.utils.data import default_collate

    from spa_lite.train.synthetic import SyntheticRooms

    ds = SyntheticRooms(scenes=batch_size, views=views, size=size, seed=seed)
    return default_collate([ds[i] for i in range(batch_size)])


def count_step_flops(method: str = "spa", preset: str = "vit-b", batch_size: int = 1, views: int = 4,
                     size: int | None = None, device: str = "cpu", **overrides: Any) -> FlopCount:
    """FLOPs of one training forward + backward of ``method`` at ``preset`` (module doc).

    ``size``: image side (default: the preset's ``img_size``); ``overrides``: config fields by
    name, as ``spa_lite.pretrain.run`` takes them (e.g. ``grid_x=64`` to count a smaller volume).
    """
    from torch.utils.flop_counter import FlopCounterMode

    from spa_lite.configs import make_config
    from spa_lite.pretrain import build_model

    check_choice("method", method, ("spa", "mae"))
    check_range("batch_size", batch_size, 1, integer=True)
    check_range("views", views, 1, integer=True)
    cfg = make_config(method, preset, overrides)
    size = size or cfg.encoder.img_size
    check_range("size", size, 1, integer=True)
    model = build_model(cfg).to(device).train()
    batch = {k: v.to(device) if torch.is_tensor(v) else v for k, v in synthetic_batch(batch_size, views, size).items()}
    gen = torch.Generator(device=device).manual_seed(0)
    counter = FlopCounterMode(display=False, depth=1)
    t0 = time.perf_counter()
    with counter:
        out = model(batch, generator=gen)
        out["loss"].backward()
    seconds = time.perf_counter() - t0
    # per operator, not per module: SPA calls encoder.forward_encoder (no module hooks) and the
    # counter files backward FLOPs under whichever module ran last
    by_op = {str(op).split(".")[-2] if str(op).count(".") > 1 else str(op): int(n)
             for op, n in counter.get_flop_counts().get("Global", {}).items()}
    return FlopCount(method, preset, batch_size, views, size, int(counter.get_total_flops()), by_op,
                     round(seconds, 2), str(device))


def gpu_hours(flops_per_sample: float, batch_size: int, grad_accum: int, steps: int, gpu: str = "h100",
              mfu: float = DEFAULT_MFU) -> float:
    """Hours on one ``gpu`` for ``steps`` optimizer steps of ``batch_size × grad_accum`` samples."""
    check_range("flops_per_sample", flops_per_sample, 0, lo_inclusive=False)
    check_range("batch_size", batch_size, 1, integer=True)
    check_range("grad_accum", grad_accum, 1, integer=True)
    check_range("steps", steps, 1, integer=True)
    check_choice("gpu", gpu, GPU_PEAK)
    check_range("mfu", mfu, 0, 1, lo_inclusive=False)
    return flops_per_sample * batch_size * grad_accum * steps / (GPU_PEAK[gpu] * mfu) / 3600.0


def estimate_rows(count: FlopCount, points: dict[str, dict[str, int]], mfu: float = DEFAULT_MFU) -> list[dict]:
    """One row per pre-training point ``{name: {"batch_size", "grad_accum", "steps"}}``: TFLOPs per
    sample, per step, in total, and the GPU-hours on every GPU of :data:`GPU_PEAK` at ``mfu``."""
    rows = []
    for name, p in points.items():
        per_step = count.per_sample * p["batch_size"] * p["grad_accum"]
        row = {"point": name, "steps": p["steps"], "samples/step": p["batch_size"] * p["grad_accum"],
               "TFLOP/sample": count.per_sample / 1e12, "TFLOP/step": per_step / 1e12,
               "PFLOP total": per_step * p["steps"] / 1e15}
        for gpu in GPU_PEAK:
            row[f"{gpu} h @ {mfu:.0%}"] = gpu_hours(count.per_sample, p["batch_size"], p["grad_accum"], p["steps"],
                                                    gpu, mfu)
        rows.append(row)
    return rows




# Counted with ``python -m spa_lite.study --budget paper --estimate --recount`` (float32, on the CPU
# of the 2-core development machine: 89 s and 10 GB for SPA, 28 s for MAE; one sample of 4 views at
# 224 px, the vit-b preset with SPA's "paper" model preset: 128×128×32 volume, 512 rays per view,
# 72 + 24 samples). --estimate prints from these unless --recount is given.
RECORDED: dict[str, FlopCount] = {
    "spa": FlopCount("spa", "vit-b", 1, 4, 224, 1_360_605_044_736,
                     {"aten.mm": 347_832_713_216, "aten.addmm": 159_341_608_960, "aten.bmm": 422_535_168,
                      "aten.convolution": 284_644_343_808, "aten.convolution_backward": 568_363_843_584},
                     88.94, "cpu"),
    "mae": FlopCount("mae", "vit-b", 1, 4, 224, 326_356_697_088,
                     {"aten.mm": 216_338_006_016, "aten.addmm": 108_169_003_008, "aten.convolution": 924_844_032,
                      "aten.convolution_backward": 924_844_032},
                     27.95, "cpu"),
}


__all__ = ["GPU_PEAK", "DEFAULT_MFU", "FlopCount", "synthetic_batch", "count_step_flops", "gpu_hours",
           "estimate_rows", "RECORDED"]
