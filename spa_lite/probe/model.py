"""The pose-probe head (paper Appendix F): BatchNorm → MLP 512/256/128 with ReLU → 7.

Input: the two views' features concatenated, [P, 2D]. Output: [P, 7] = (xyz translation,
raw quaternion w, x, y, z); :func:`spa_lite.probe.train.predict` normalises the
quaternion and fixes its sign.
"""
from __future__ import annotations

import torch
import torch.nn as nn

from spa_lite.utils.validate import check_range

PAPER_HIDDEN = (512, 256, 128)  # Appendix F: four linear layers, three ReLUs


class PoseProbe(nn.Module):
    """BatchNorm1d over the concatenated features, then Linear/ReLU layers, then Linear → out_dim."""

    def __init__(self, in_dim: int, hidden: tuple[int, ...] = PAPER_HIDDEN, out_dim: int = 7) -> None:
        super().__init__()
        check_range("in_dim", in_dim, 1, integer=True)
        check_range("out_dim", out_dim, 1, integer=True)
        for h in hidden:
            check_range("hidden", h, 1, integer=True)
        layers: list[nn.Module] = [nn.BatchNorm1d(in_dim)]
        prev = in_dim
        for h in hidden:
            layers += [nn.Linear(prev, h), nn.ReLU()]
            prev = h
        layers.append(nn.Linear(prev, out_dim))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)  # [P, in_dim] → [P, out_dim]


__all__ = ["PoseProbe", "PAPER_HIDDEN"]
