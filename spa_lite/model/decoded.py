"""A positive control's own decoder as a feature source: the state it predicts from a frame.

``decoded:<run folder>`` loads a supervised run of target ``state`` (:mod:`spa_lite.model.supervised`: the
kit's ViT with a linear head from [CLS] to the 39-D Meta-World state, standardised) and gives, as its
``cls``, the head's output — the encoder's *decoded* simulator state. Beside the same encoder's raw [CLS]
(``zoo:sup-state-metaworld-5k``) and the true state (the ceiling), it splits the question "why can behaviour
cloning not see the positive control?" in two: if BC on the decoded state succeeds where BC on [CLS] fails,
the information is in the features and the policy does not extract it from 10 demos; if it fails too, the
decoding error itself (its held-out MSE) is what the policy cannot act on (issue 26).
"""
from __future__ import annotations

from pathlib import Path

import torch
import torch.nn as nn

from spa_lite.model.encoder import PatchGrid, freeze
from spa_lite.model.external import ExternalConfig


class DecodedState(PatchGrid, nn.Module):
    """``forward_features(images)`` → ``cls``: the run's predicted state [B, S]; ``patch_tokens``: the encoder's."""

    def __init__(self, model: nn.Module, name: str) -> None:
        super().__init__()
        self.encoder, self.state_head = model.encoder, model.state_head
        c = self.encoder.config
        self.config = ExternalConfig(c.img_size, c.patch_size, int(self.state_head.out_features), family="decoded",
                                     model_name=name)

    def forward_features(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        out = self.encoder.forward_features(images)
        return {"cls": self.state_head(out["cls"]), "patch_tokens": out["patch_tokens"]}

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.forward_features(images)["cls"]


def load_decoded(body: str, param: str = "encoder") -> DecodedState:
    """``decoded:<run folder>`` of a ``sup`` run with target ``state`` (its EMA model)."""
    from spa_lite.train.report import load_run_model

    run = Path(body)
    if not (run / "config.json").is_file() or not (run / "checkpoint.pt").is_file():
        raise ValueError(f"{param}='decoded:{body}' is not a run folder (config.json and checkpoint.pt); allowed: "
                         f"the run folder of a sup run with target state (e.g. results/zoo/runs/sup-state-metaworld)")
    model, cfg = load_run_model(run)
    target = (cfg.get("model") or {}).get("target")
    if cfg.get("method") != "sup" or target != "state":
        raise ValueError(f"{param}='decoded:{body}' is a {cfg.get('method')!r} run with target {target!r}; allowed: a "
                         f"sup run with target 'state' (its head decodes the state from [CLS])")
    return freeze(DecodedState(model, run.name))


__all__ = ["DecodedState", "load_decoded"]
