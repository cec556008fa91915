"""Training hyper-parameters (paper Sec. 4 and Appendix E.2), with a CPU-sized preset.

The paper trains with AdamW (weight decay 0.04), OneCycle (pct_start 0.05, div 100,
final div 1000), an EMA of the weights (0.999), gradient clipping 1.0 and gradient
accumulation (8 batches); the ViT-B lr is 8e-4 at an effective batch of 1280. The tiny
preset keeps every rule and shrinks only the batch, the step count and the lr.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from spa_lite.utils.validate import check_choice, check_range

AUGMENTS = ("none", "color_jitter")
DEVICES = ("auto", "cpu", "cuda")
SPLITS = ("train", "all")


@dataclass
class TrainConfig:
    """One pre-training run's optimisation (defaults = the ``tiny`` preset); a CLI flag each (``--train.grad-accum 2``)."""

    steps: int = 2000  # optimizer steps (the OneCycle schedule spans exactly these)
    batch_size: int = 2  # samples per micro-batch per process (each sample has V views)
    grad_accum: int = 1  # micro-batches accumulated per optimizer step (paper: 8)
    lr: float = 1e-3  # peak learning rate of the OneCycle schedule (paper ViT-B: 8e-4)
    weight_decay: float = 0.04  # AdamW decoupled weight decay (not on norms, biases, tokens)
    beta2: float = 0.95  # AdamW second-moment decay (MAE's 0.95); beta1 follows OneCycle
    pct_start: float = 0.05  # OneCycle share of steps spent warming up
    div_factor: float = 100.0  # OneCycle initial lr = lr / div_factor
    final_div_factor: float = 1000.0  # OneCycle final lr = initial lr / final_div_factor
    cycle_momentum: bool = True  # OneCycle cycles AdamW's beta1 between 0.85 and 0.95 (torch default)
    ema_decay: float = 0.999  # EMA of the weights; the EMA encoder is what downstream uses
    ema_warmup: bool = True  # use min(decay, (1+t)/(10+t)) so short runs are not dominated by the init
    grad_clip: float = 1.0  # max global gradient norm; 0 = off
    layer_decay: float | None = None  # layer-wise lr decay for the encoder (paper with MAE init: 0.8); None = off
    init_from: str | None = None  # start the encoder from this run folder / checkpoint's EMA encoder (e.g. an MAE run)
    bf16: bool = False  # bfloat16 autocast for the forward pass (weights and optimizer stay float32)
    seed: int = 0  # seeds init, data order, masking, rays and augmentation
    log_every: int = 1  # write a metrics.csv row every this many steps
    ckpt_every: int = 100  # write checkpoint.pt every this many steps (and at the end / on stop)
    snapshot_steps: tuple[int, ...] = ()  # also keep snapshots/step_<N>/ (EMA model, no optimizer) at these steps
    num_workers: int = 0  # DataLoader worker processes
    split: Literal["train", "all"] = "train"  # dataset split to train on ("train" keeps val scenes held out)
    augment: Literal["none", "color_jitter"] = "color_jitter"  # same for every method (Finding 5's fairness)
    jitter_prob: float = 0.5  # probability per view of photometric jitter (Appendix E.2: 0.5)
    device: Literal["auto", "cpu", "cuda"] = "auto"  # "auto" = cuda when available

    def __post_init__(self) -> None:
        check_range("steps", self.steps, 1, integer=True)
        check_range("batch_size", self.batch_size, 1, integer=True)
        check_range("grad_accum", self.grad_accum, 1, integer=True)
        check_range("lr", self.lr, 0, lo_inclusive=False)
        check_range("weight_decay", self.weight_decay, 0)
        check_range("beta2", self.beta2, 0, 1, hi_inclusive=False)
        check_range("pct_start", self.pct_start, 0, 1, lo_inclusive=False, hi_inclusive=False)
        check_range("div_factor", self.div_factor, 1)
        check_range("final_div_factor", self.final_div_factor, 1)
        check_range("ema_decay", self.ema_decay, 0, 1, hi_inclusive=False)
        check_range("grad_clip", self.grad_clip, 0)
        if self.layer_decay is not None:
            check_range("layer_decay", self.layer_decay, 0, 1, lo_inclusive=False)
        check_range("seed", self.seed, 0, integer=True)
        if self.init_from is not None and (not isinstance(self.init_from, str) or not self.init_from):
            raise ValueError(f"init_from={self.init_from!r} must be a run folder or checkpoint path (or None)")
        check_range("log_every", self.log_every, 1, integer=True)
        check_range("ckpt_every", self.ckpt_every, 1, integer=True)
        if isinstance(self.snapshot_steps, int) or not all(
                isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in self.snapshot_steps):
            raise ValueError(f"snapshot_steps={self.snapshot_steps!r} must be a list of positive step counts")
        self.snapshot_steps = tuple(sorted(set(self.snapshot_steps)))
        check_range("num_workers", self.num_workers, 0, integer=True)
        check_choice("split", self.split, SPLITS)
        check_choice("augment", self.augment, AUGMENTS)
        check_range("jitter_prob", self.jitter_prob, 0, 1)
        check_choice("device", self.device, DEVICES)


__all__ = ["TrainConfig", "AUGMENTS", "DEVICES", "SPLITS"]
