"""Feature sources for the embodied evaluation: encoders, and the raw-pixel control.

``control:pixels8`` is the embodied twin of the pose probe's pixel control
(:mod:`spa_lite.probe.controls`): the rendered frame area-downsampled to 8×8×3 = 192 numbers
(the tiny ViT's width) stands in for the [CLS] feature, and goes through the same history
fusion, proprio, policy and rollouts. An encoder that does no better than it has added nothing
the pixels did not already give the policy — and it is one more point (with its probe error)
for our Fig. 6. Every other spec goes to :func:`spa_lite.load_encoder`.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

PREFIX = "control:"
EMBODIED_CONTROLS = ("pixels8",)


@dataclass(frozen=True)
class PixelControlConfig:
    """Shape facts the embodied code reads from an encoder's config."""

    img_size: int = 64  # default render size (any multiple of patch_size works)
    patch_size: int = 8  # frames must be a multiple of this (8×8 area pooling)
    side: int = 8  # output grid side: side² × 3 features
    embed_dim: int = 192  # = side² × 3


class PixelControl(nn.Module):
    """Frames [B, 3, H, W] in [0, 1] → ``{"cls": [B, 192]}``: the 8×8 area-downsampled image."""

    def __init__(self, cfg: PixelControlConfig | None = None) -> None:
        super().__init__()
        self.config = cfg or PixelControlConfig()
        self.embed_dim = self.config.embed_dim
        self.register_buffer("_anchor", torch.zeros(1), persistent=False)  # gives the module a device

    @torch.no_grad()
    def forward_features(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images must be [B, 3, H, W] in [0, 1], got {tuple(images.shape)}")
        s = self.config.side
        return {"cls": F.adaptive_avg_pool2d(images, (s, s)).flatten(1)}  # [B, 3·s·s]

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.forward_features(images)["cls"]


READOUT_HELP = ("what the policy reads from each encoder: cls (VC-1's and the paper's; default), mean or grid:K "
                "(spa_lite.model.readout); the same as the suffix ENCODER@READOUT; controls keep their feature")
NON_ENCODERS = ("state", "proprio")  # the ceilings' / blind controls' names where an encoder could stand


def readout_specs(encoders, readout: str = "cls") -> list[str]:
    """Every encoder spec read out with ``readout`` (the ``--readout`` flag of the embodied CLIs); controls and
    the state / proprio sentinels have no tokens and are kept as they are."""
    from spa_lite.model.readout import with_readout

    return [e if is_control(e) or str(e) in NON_ENCODERS else with_readout(e, readout) for e in encoders]


def is_control(spec) -> bool:
    return isinstance(spec, str) and spec.startswith(PREFIX)


def load_feature_encoder(spec: str):
    """A frozen feature source for the embodied evaluation: ``control:pixels8`` or anything
    :func:`spa_lite.load_encoder` accepts (run folder, checkpoint, ``random:<preset>[:<seed>]``), with
    an optional readout suffix ``@mean`` / ``@grid:K`` (:mod:`spa_lite.model.readout`; default [CLS]):
    the policy then reads that readout, and the encoder's fingerprint and the method name carry it."""
    from spa_lite.model.readout import DEFAULT_READOUT, ReadoutEncoder, split_spec

    spec, readout = split_spec(spec)
    if readout != DEFAULT_READOUT:
        if is_control(spec):
            raise ValueError(f"encoder={spec}@{readout}: a control has no tokens to read out; allowed: the control "
                             f"without a readout suffix")
        return ReadoutEncoder(load_feature_encoder(spec), readout).eval()
    if is_control(spec):
        kind = spec[len(PREFIX):]
        if kind not in EMBODIED_CONTROLS:
            raise ValueError(f"encoder={spec!r}: the embodied evaluation has no control {kind!r}; allowed: "
                             f"{[PREFIX + k for k in EMBODIED_CONTROLS]} (the probe's other controls need no images)")
        return PixelControl().eval()
    from spa_lite import load_encoder

    return load_encoder(spec)


__all__ = ["PixelControl", "PixelControlConfig", "is_control", "load_feature_encoder", "EMBODIED_CONTROLS", "readout_specs",
           "READOUT_HELP"]
