"""``--device {auto,cpu,cuda}`` for the stages that run a frozen encoder (probe, embodied).

The pre-trainer resolves its device in :mod:`spa_lite.train.ddp` (per local rank); this is the
single-process twin for the downstream stages, with the same three choices and one error for a
bad value or a CUDA request without CUDA.
"""
from __future__ import annotations

import torch

from spa_lite.utils.validate import check_choice

DEVICES = ("auto", "cpu", "cuda")


def resolve_device(device: str | torch.device | None, name: str = "device") -> torch.device | None:
    """``"auto"`` → cuda when available, else cpu; ``"cpu"`` / ``"cuda"`` as asked; None → None
    (the caller keeps its modules where they are). ``ValueError`` names ``name``, the value and
    what is allowed."""
    if device is None:
        return None
    if isinstance(device, torch.device):
        device = device.type
    check_choice(name, device, DEVICES)
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"{name}='cuda' was asked for but CUDA is not available on this machine "
                         f"(torch {torch.__version__}, cuda build: {torch.version.cuda}); allowed here: 'cpu' or 'auto'")
    if device == "cuda" or (device == "auto" and torch.cuda.is_available()):
        return torch.device("cuda")
    return torch.device("cpu")


def module_device(module: torch.nn.Module) -> torch.device:
    """Where a module's first parameter (else buffer) lives; cpu for a module with neither."""
    for t in module.parameters():
        return t.device
    for t in module.buffers():
        return t.device
    return torch.device("cpu")


__all__ = ["DEVICES", "resolve_device", "module_device"]
