"""Exponential moving average of a model's weights (paper Sec. 4: decay 0.999).

``ema ← d·ema + (1 − d)·θ`` after every optimizer step; buffers are copied. With ``warmup``
the decay is ``min(d, (1 + t) / (10 + t))`` at update ``t`` (TensorFlow's
``ExponentialMovingAverage(num_updates=...)``), so that a run of a few hundred steps is not
an average dominated by the random initialisation (0.999**300 ≈ 0.74).
"""
from __future__ import annotations

import copy

import torch
import torch.nn as nn


class ModelEMA(nn.Module):
    def __init__(self, model: nn.Module, decay: float = 0.999, warmup: bool = True) -> None:
        super().__init__()
        self.module = copy.deepcopy(model).eval()
        for p in self.module.parameters():
            p.requires_grad_(False)
        self.decay = decay
        self.warmup = warmup
        self.register_buffer("num_updates", torch.zeros((), dtype=torch.long))

    def current_decay(self) -> float:
        t = int(self.num_updates)
        return min(self.decay, (1.0 + t) / (10.0 + t)) if self.warmup else self.decay

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        d = self.current_decay()
        src = dict(model.named_parameters())
        for name, p in self.module.named_parameters():
            p.lerp_(src[name].detach().to(p.dtype), 1.0 - d)  # p = d·p + (1−d)·θ
        src_b = dict(model.named_buffers())
        for name, b in self.module.named_buffers():
            b.copy_(src_b[name])
        self.num_updates += 1


__all__ = ["ModelEMA"]
