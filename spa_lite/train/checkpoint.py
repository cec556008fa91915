"""Atomic checkpoints holding everything a bit-identical resume needs.

``RUN/checkpoint.pt`` is one dict (the contract in :mod:`spa_lite.model.encoder`):
``encoder_config`` (asdict), ``encoder_ema`` and ``encoder`` (encoder state dicts; EMA is
what :func:`spa_lite.load_encoder` returns), ``model`` and ``model_ema`` (full state dicts),
``optimizer``, ``scheduler``, ``step`` (optimizer steps done), ``config`` (the resolved run
config), ``method``, ``rng`` (one entry per process: torch / numpy / python / CUDA global
states and the explicit generators for masking + rays and augmentation), and ``metrics``
(the logged rows so far, so ``metrics.csv`` can be rebuilt to match the checkpoint exactly).
The data order needs no state: it is a pure function of (seed, step), see
:mod:`spa_lite.train.sampler`.
"""
from __future__ import annotations

import dataclasses
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from spa_lite.model.encoder import CHECKPOINT_NAME
from spa_lite.utils.io import atomic_torch_save, safe_torch_load


def _numpy_state_plain(state: tuple) -> list:
    """``np.random.get_state()`` as tensors and numbers only, so the checkpoint loads with
    ``weights_only=True`` (a numpy array would need numpy's unpickling globals)."""
    name, keys, pos, has_gauss, cached = state
    return [str(name), torch.from_numpy(np.asarray(keys, dtype=np.uint32).astype(np.int64)), int(pos),
            int(has_gauss), float(cached)]


def _numpy_state_of(saved) -> tuple:
    name, keys, pos, has_gauss, cached = saved
    keys = keys.numpy() if isinstance(keys, torch.Tensor) else np.asarray(keys)
    return str(name), keys.astype(np.uint32), int(pos), int(has_gauss), float(cached)


def rng_state(generators: dict[str, torch.Generator]) -> dict[str, Any]:
    """Every random state of this process (tensors, numbers and strings only)."""
    state = {"torch": torch.get_rng_state(), "numpy": _numpy_state_plain(np.random.get_state()),
             "python": random.getstate(), "generators": {k: g.get_state() for k, g in generators.items()}}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any], generators: dict[str, torch.Generator]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(_numpy_state_of(state["numpy"]))
    random.setstate(state["python"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    for k, g in generators.items():
        g.set_state(state["generators"][k])


def save_checkpoint(path: str | Path, *, model: torch.nn.Module, ema, optimizer, scheduler, step: int,
                    config: dict, method: str, rng: list[dict], metrics: list[dict]) -> None:
    """Write the checkpoint atomically (a crash leaves the previous one intact)."""
    ckpt = {
        "encoder_config": dataclasses.asdict(model.encoder.config),
        "encoder_ema": ema.module.encoder.state_dict() if ema is not None else model.encoder.state_dict(),
        "encoder": model.encoder.state_dict(),
        "model": model.state_dict(),
        "model_ema": ema.state_dict() if ema is not None else None,
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "scheduler": scheduler.state_dict() if scheduler is not None else None,
        "step": int(step),
        "config": config,
        "method": method,
        "rng": rng,
        "metrics": metrics,
    }
    atomic_torch_save(ckpt, path)


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict:
    ckpt = safe_torch_load(path, "checkpoint", map_location=map_location)  # never runs code from the file
    if not isinstance(ckpt, dict):
        raise ValueError(f"checkpoint={str(path)!r} holds a {type(ckpt).__name__}, not a dict; it is not a "
                         f"resumable spa-lite run")
    for key in ("model", "optimizer", "scheduler", "step", "config", "rng"):
        if key not in ckpt:
            raise ValueError(f"checkpoint={str(path)!r} lacks {key!r}; it is not a resumable spa-lite run")
    return ckpt


def load_weights(path: str | Path, map_location: str | torch.device = "cpu") -> dict:
    """A checkpoint or a snapshot (``spa_lite.train.loop.save_snapshot``: no optimizer, no RNG) for
    evaluation: it must hold ``model`` or ``model_ema``."""
    ckpt = safe_torch_load(path, "checkpoint", map_location=map_location)
    if not isinstance(ckpt, dict) or (ckpt.get("model") is None and ckpt.get("model_ema") is None):
        raise ValueError(f"checkpoint={str(path)!r} holds neither 'model' nor 'model_ema'; not an spa-lite run")
    return ckpt


def checkpoint_path(run_dir: str | Path) -> Path:
    return Path(run_dir) / CHECKPOINT_NAME


__all__ = ["save_checkpoint", "load_checkpoint", "load_weights", "rng_state", "set_rng_state", "checkpoint_path"]
