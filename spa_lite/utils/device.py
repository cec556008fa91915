"""``--device {auto,cpu,cuda}`` for the stages that run a frozen encoder (probe, embodied).

The pre-trainer resolves its device in :mod:`spa_lite.train.ddp` (per local rank); this is the
single-process twin for the downstream stages, with the same three choices and one error for a
bad value or a CUDA request without CUDA.
"""
from __future__ import annotations

import contextlib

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


@contextlib.contextmanager
def flush_denormals(enabled: bool = True):
    """Flush float32 denormals to zero on the CPU inside the block (restored to torch's default after).

    NeuS's sigmoid(s · inv_s) underflows into the denormal range (|s · inv_s| > 87) once the sharpness
    grows, and denormal arithmetic is slow on x86: measured on the tiny SPA step at step 600 of a zoo run,
    4.0 → 1.2 CPU s per step (the same weights and batch, flush off / on). Values below
    1.2e-38 become 0, which changes nothing a float32 model can resolve; runs stay bit-identical to
    themselves (every run and resume does the same)."""
    ok = enabled and torch.set_flush_denormal(True)
    try:
        yield bool(ok)
    finally:
        if ok:
            torch.set_flush_denormal(False)
