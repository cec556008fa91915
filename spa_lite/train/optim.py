"""AdamW parameter groups (no decay on norms, biases, tokens), layer-wise lr decay, OneCycle.

Layer ids follow BEiT / MAE fine-tuning: the patch embedding and the [CLS] / mask tokens are
layer 0, encoder block ``i`` is layer ``i + 1``, the final encoder norm and every parameter
outside the encoder (decoder, volume, heads) are layer ``depth + 1``. With layer decay ``d``
a layer's lr is scaled by ``d ** (depth + 1 - layer_id)`` (paper Appendix E.2 uses 0.8 when
it starts from an MAE-pretrained encoder).
"""
from __future__ import annotations

import re

import torch
import torch.nn as nn

from spa_lite.train.config import TrainConfig

# Parameters that AdamW should not decay: 1-D tensors (norm weights, biases) and tokens /
# learned embeddings (ViT tokens; SPA's voxel queries and empty-view feature).
_NO_DECAY_LEAVES = ("cls_token", "mask_token", "pos_embed", "query", "empty")


def no_weight_decay(name: str, param: torch.Tensor) -> bool:
    return param.ndim <= 1 or name.rsplit(".", 1)[-1] in _NO_DECAY_LEAVES


def layer_id(name: str, depth: int, prefix: str = "encoder.") -> int:
    """Layer index of parameter ``name`` (see the module docstring)."""
    if not name.startswith(prefix):
        return depth + 1
    rest = name[len(prefix):]
    if rest.startswith(("patch_embed", "cls_token", "mask_token", "pos_embed")):
        return 0
    m = re.match(r"blocks\.(\d+)\.", rest)
    if m:
        return int(m.group(1)) + 1
    return depth + 1


def param_groups(model: nn.Module, weight_decay: float, layer_decay: float | None = None,
                 depth: int | None = None) -> list[dict]:
    """AdamW groups keyed by (layer, decay?). Each group has ``lr_scale`` (1 without layer decay)."""
    if depth is None:
        depth = model.encoder.config.depth if hasattr(model, "encoder") else 0
    groups: dict[tuple[int, bool], dict] = {}
    for name, p in model.named_parameters():
        if not p.requires_grad:
            continue
        lid = layer_id(name, depth) if layer_decay is not None else depth + 1
        nd = no_weight_decay(name, p)
        key = (lid, nd)
        if key not in groups:
            scale = 1.0 if layer_decay is None else layer_decay ** (depth + 1 - lid)
            groups[key] = {"params": [], "names": [], "weight_decay": 0.0 if nd else weight_decay,
                           "lr_scale": scale, "layer_id": lid}
        groups[key]["params"].append(p)
        groups[key]["names"].append(name)
    return [groups[k] for k in sorted(groups)]


def adamw_implementation(model: nn.Module) -> dict[str, bool]:
    """``fused=True`` (one multi-tensor kernel per step; on CPU too since torch 2.4: measured 42 → 18 ms
    per tiny SPA step) when every parameter is a float32/float64 tensor on CPU or CUDA, else
    ``foreach``. Same update rule; tests/test_kernels.py checks it against the per-parameter loop."""
    params = [p for p in model.parameters() if p.requires_grad]
    ok = params and all(p.device.type in ("cpu", "cuda") and p.dtype in (torch.float32, torch.float64)
                        for p in params)
    return {"fused": True} if ok else {"foreach": True}


def build_optimizer(model: nn.Module, cfg: TrainConfig) -> tuple[torch.optim.Optimizer, torch.optim.lr_scheduler.OneCycleLR]:
    """AdamW over :func:`param_groups` and a OneCycle schedule spanning ``cfg.steps`` steps."""
    groups = param_groups(model, cfg.weight_decay, cfg.layer_decay)
    for g in groups:
        g["lr"] = cfg.lr * g["lr_scale"]
    opt = torch.optim.AdamW(groups, lr=cfg.lr, betas=(0.9, cfg.beta2), weight_decay=cfg.weight_decay,
                            **adamw_implementation(model))
    pct = cfg.pct_start
    if abs(pct * cfg.steps - 1.0) < 1e-9:
        # torch's warm-up phase then ends at step 0 and OneCycleLR divides by zero; a hair more
        # warm-up gives the same schedule values up to ~1e-9.
        pct = pct * (1 + 1e-6)
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=[cfg.lr * g["lr_scale"] for g in groups], total_steps=cfg.steps,
        pct_start=pct, div_factor=cfg.div_factor, final_div_factor=cfg.final_div_factor,
        anneal_strategy="cos", cycle_momentum=cfg.cycle_momentum, base_momentum=0.85, max_momentum=0.95)
    return opt, sched


def onecycle_lr(step: int, total: int, max_lr: float, pct_start: float, div_factor: float,
                final_div_factor: float) -> float:
    """Closed-form OneCycle (cosine) lr at ``step`` — what torch's ``OneCycleLR`` should give."""
    import math

    initial = max_lr / div_factor
    final = initial / final_div_factor
    warm_end = float(pct_start * total) - 1
    if step <= warm_end:
        t, a, b = step / warm_end, initial, max_lr
    else:
        t, a, b = (step - warm_end) / (total - 1 - warm_end), max_lr, final
    return b + (a - b) / 2.0 * (math.cos(math.pi * t) + 1)


__all__ = ["adamw_implementation", "param_groups", "layer_id", "no_weight_decay", "build_optimizer", "onecycle_lr"]
