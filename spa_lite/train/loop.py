"""The pre-training loop shared by every method (SPA, MAE): one model, one dataset, one config.

A model is any ``nn.Module`` with ``.encoder`` whose ``forward(batch, generator)`` returns
``"loss"`` (what is back-propagated) plus ``"loss/<name>"`` and ``"metric/<name>"`` scalars
(the shared contract). Per optimizer step the loop: reads ``grad_accum`` micro-batches from a
resumable sampler, applies the method-independent augmentation, runs forward (optionally in
bf16 autocast) and backward, clips the global gradient norm, steps AdamW and OneCycle,
updates the EMA, and logs a ``metrics.csv`` row (every loss and metric, lr, grad norm, time).

Resume: if ``RUN/checkpoint.pt`` exists, the run continues from it — model, EMA, optimizer,
scheduler, every RNG state and the data position — and gives the numbers an uninterrupted
run gives (exactly, on CPU). A non-finite loss or gradient stops the run with
:class:`NonFiniteLossError` naming the step and the values; the last good checkpoint stays.
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import pandas as pd
import torch
import torch.nn as nn
from torch.utils.data import DataLoader, Dataset
from spa_lite.utils.progress import progress as tqdm

from spa_lite.train import ddp
from spa_lite.train.augment import augment_batch
from spa_lite.train.checkpoint import checkpoint_path, load_checkpoint, rng_state, save_checkpoint, set_rng_state
from spa_lite.train.config import TrainConfig
from spa_lite.train.ema import ModelEMA
from spa_lite.train.optim import build_optimizer
from spa_lite.train.sampler import ResumableBatchSampler
from spa_lite.utils.io import atomic_torch_save, atomic_write_csv, atomic_write_text
from spa_lite.utils.seed import seed_everything

METRICS_NAME = "metrics.csv"


class NonFiniteLossError(RuntimeError):
    """A loss or gradient became NaN/inf; the message names the step and the values."""


def _to_device(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    return {k: v.to(device, non_blocking=True) if torch.is_tensor(v) else v for k, v in batch.items()}


def _generators(cfg: TrainConfig, rank: int, device: torch.device) -> dict[str, torch.Generator]:
    # Distinct streams per process (different masks / rays / jitter on each rank), fixed by the seed.
    model_gen = torch.Generator(device=device).manual_seed(cfg.seed * 1_000_003 + 2 * rank + 1)
    aug_gen = torch.Generator().manual_seed(cfg.seed * 1_000_003 + 2 * rank + 2)
    return {"model": model_gen, "augment": aug_gen}


def write_metrics(out: Path, rows: list[dict]) -> None:
    atomic_write_csv(out / METRICS_NAME, pd.DataFrame(rows, columns=_columns(rows)))


def _columns(rows: list[dict]) -> list[str]:
    first = ["step", "loss"]
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys and k not in first]
    tail = ["lr", "grad_norm", "clipped", "time_s", "elapsed_s", "cpu_s"]
    mid = sorted(k for k in keys if k not in tail)
    return first + mid + [k for k in tail if k in keys]


def train(model: nn.Module, dataset: Dataset, cfg: TrainConfig, out: str | Path, *, run_config: dict,
          method: str, stop_after: int | None = None, progress: bool = True) -> dict[str, Any]:
    """Train ``model`` in place for ``cfg.steps`` optimizer steps, resuming from ``out`` if possible.

    ``run_config`` (the resolved configs, saved in the checkpoint) must match a checkpoint
    being resumed. ``stop_after`` ends this invocation after that many steps (checkpoint
    written), as an interruption would. Returns ``{"step", "done", "rows", "model", "ema"}``.
    """
    from spa_lite.utils.device import flush_denormals

    out = Path(out)
    info = ddp.init_distributed(cfg.device)
    try:
        with flush_denormals(info.device.type == "cpu"):  # 3x faster once NeuS's sigmoid underflows
            return _train(model, dataset, cfg, out, run_config, method, stop_after, progress, info)
    finally:
        ddp.cleanup(info)


def _train(model, dataset, cfg, out, run_config, method, stop_after, progress, info: ddp.DistInfo):
    device = info.device
    model.to(device)
    ema = ModelEMA(model, cfg.ema_decay, cfg.ema_warmup)
    optimizer, scheduler = build_optimizer(model, cfg)
    gens = _generators(cfg, info.rank, device)
    seed_everything(cfg.seed * 1_000_003 + info.rank)  # global streams (dropout, drop-path); a resume overwrites
    rows: list[dict] = []
    start = 0
    ck = checkpoint_path(out)
    if ck.is_file():
        state = load_checkpoint(ck, map_location="cpu")  # RNG states must stay CPU tensors
        diff = config_differences(state["config"], run_config)
        if diff:
            raise ValueError(f"out={str(out)!r} holds a run with a different config (keys {diff}); "
                             f"use a new out folder to start another run")
        if len(state["rng"]) != info.world_size:
            raise ValueError(f"checkpoint was written by {len(state['rng'])} processes, now {info.world_size}; "
                             f"resume with the same number of processes")
        model.load_state_dict(state["model"])
        ema.load_state_dict(state["model_ema"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        set_rng_state(state["rng"][info.rank], gens)
        start, rows = int(state["step"]), list(state["metrics"])
    if start >= cfg.steps:
        return {"step": start, "done": True, "rows": rows, "model": model, "ema": ema}

    net = model
    if info.distributed:
        net = nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None,
            # a model whose every parameter is used in every step may say so (saves a graph traversal)
            find_unused_parameters=getattr(model, "ddp_find_unused_parameters", True))
    sampler = ResumableBatchSampler(len(dataset), cfg.batch_size, seed=cfg.seed, rank=info.rank,
                                    world_size=info.world_size, start_batch=start * cfg.grad_accum)
    # The loader's own generator: creating its iterator must not draw from the global RNG
    # (that would shift a resumed run's dropout / drop-path stream by one draw).
    loader = DataLoader(dataset, batch_sampler=sampler, num_workers=cfg.num_workers,
                        pin_memory=device.type == "cuda", persistent_workers=False,
                        generator=torch.Generator().manual_seed(cfg.seed))
    batches = iter(loader)
    params = [p for p in model.parameters() if p.requires_grad]
    elapsed = float(rows[-1]["elapsed_s"]) if rows else 0.0
    end = cfg.steps if stop_after is None else min(cfg.steps, start + stop_after)

    def checkpoint(step: int) -> None:
        states = ddp.gather_objects(rng_state(gens), info)  # collective
        if info.is_main:
            save_checkpoint(ck, model=model, ema=ema, optimizer=optimizer, scheduler=scheduler, step=step,
                            config=run_config, method=method, rng=states, metrics=rows)
            write_metrics(out, rows)
        ddp.barrier(info)

    bar = tqdm(range(start, end), initial=start, total=cfg.steps, desc=f"pretrain {method}",
               disable=not (progress and info.is_main), dynamic_ncols=True)
    model.train()
    for step in bar:
        t0, c0 = time.perf_counter(), time.process_time()
        optimizer.zero_grad(set_to_none=True)
        sums: dict[str, float] = {}
        bad: str | None = None
        for micro in range(cfg.grad_accum):
            batch = augment_batch(_to_device(next(batches), device), cfg.augment, cfg.jitter_prob, gens["augment"])
            sync = micro == cfg.grad_accum - 1 or not info.distributed
            ctx = net.no_sync() if not sync else torch.enable_grad()
            with ctx:
                with torch.autocast(device_type=device.type, dtype=torch.bfloat16, enabled=cfg.bf16):
                    outs = net(batch, generator=gens["model"])
                loss = outs["loss"].float()
                terms = {k: float(v.detach().float()) for k, v in outs.items() if k != "loss"}
                if not math.isfinite(float(loss.detach())):
                    bad = f"loss={float(loss.detach())}" + "".join(f", {k}={v:.6g}" for k, v in terms.items())
                if ddp.any_flag(bad is not None, info):
                    break
                (loss / cfg.grad_accum).backward()
            for k, v in {"loss": float(loss.detach()), **terms}.items():
                sums[k] = sums.get(k, 0.0) + v / cfg.grad_accum
        gnorm = torch.tensor(float("nan"))
        if bad is None:
            gnorm = torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip if cfg.grad_clip > 0 else float("inf"))
            if not math.isfinite(float(gnorm)):
                bad = f"gradient norm={float(gnorm)} (loss={sums.get('loss')})"
        if ddp.any_flag(bad is not None, info):
            last = rows[-1]["step"] if rows else 0
            if info.is_main:
                write_metrics(out, rows)
            kept = f"the last good checkpoint (step {_ckpt_step(ck)}) is kept in {ck}" if ck.is_file() else \
                "no checkpoint had been written yet"
            raise NonFiniteLossError(f"non-finite value at step {step + 1} (last logged step {last}): "
                                     f"{bad or 'on another rank'}; training stopped, {kept}")
        lr = max(scheduler.get_last_lr())
        optimizer.step()
        scheduler.step()
        ema.update(model)
        dt = time.perf_counter() - t0
        elapsed += dt
        done = step + 1
        if done % cfg.log_every == 0 or done == end:
            keys = sorted(sums)
            vals = ddp.all_reduce_mean(torch.tensor([sums[k] for k in keys], dtype=torch.float64, device=device), info)
            row = {"step": done, **{k: float(v) for k, v in zip(keys, vals.tolist())},
                   "lr": lr, "grad_norm": float(gnorm),
                   "clipped": float(cfg.grad_clip > 0 and float(gnorm) > cfg.grad_clip),  # share of clipped steps
                   "time_s": dt, "elapsed_s": elapsed,
                   "cpu_s": time.process_time() - c0}  # CPU time of this process (all threads): load-independent
            rows.append(row)
            bar.set_postfix(loss=f"{row['loss']:.4f}")
        if done % cfg.ckpt_every == 0 or done == end or done in cfg.snapshot_steps:
            checkpoint(done)
        if done in cfg.snapshot_steps and info.is_main:
            save_snapshot(out, done)
    bar.close()
    return {"step": end, "done": end >= cfg.steps, "rows": rows, "model": model, "ema": ema}


# Train fields that do not change the numbers; a resume may change them.
_OPERATIONAL = ("num_workers", "ckpt_every", "snapshot_steps")

SNAPSHOTS = "snapshots"


def snapshot_dir(run_dir: str | Path, step: int) -> Path:
    """``RUN/snapshots/step_<N>``: a run-folder-shaped copy of the run at step N (see save_snapshot)."""
    return Path(run_dir) / SNAPSHOTS / f"step_{int(step):06d}"


def save_snapshot(run_dir: str | Path, step: int) -> Path:
    """Keep the run as it is at ``step`` (just checkpointed) under ``snapshot_dir``: the checkpoint
    without optimizer, scheduler and RNG state, plus config.json / environment.json / metrics.csv up
    to that step, so the folder loads like any run (``load_encoder``, ``load_run_model``, the held-out
    report) and never resumes. Written atomically; an existing snapshot is kept as it is."""
    run_dir = Path(run_dir)
    dest = snapshot_dir(run_dir, step)
    if (dest / "checkpoint.pt").is_file():
        return dest
    state = load_checkpoint(checkpoint_path(run_dir), map_location="cpu")
    keep = {k: state[k] for k in ("encoder_config", "encoder_ema", "model_ema", "step", "config", "method")}
    keep["snapshot_of"] = str(run_dir)
    dest.mkdir(parents=True, exist_ok=True)
    for name in ("config.json", "environment.json"):
        if (run_dir / name).is_file():
            atomic_write_text(dest / name, (run_dir / name).read_text())
    write_metrics(dest, [r for r in state["metrics"] if r["step"] <= step])
    atomic_torch_save(keep, dest / "checkpoint.pt")
    return dest


def config_differences(old: dict, new: dict) -> list[str]:
    """Keys (``section.field``) whose values differ between two run configs, ignoring operational ones."""
    a, b = _comparable(old), _comparable(new)
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))


def _comparable(run_config: dict, prefix: str = "") -> dict:
    """Leaf path (``model.loss.depth_loss``) → value, without the operational train fields."""
    flat = {}
    for k, v in run_config.items():
        if isinstance(v, dict) and k != "depth_stats":
            flat.update(_comparable(v, f"{prefix}{k}."))
        elif not (prefix == "train." and k in _OPERATIONAL):
            flat[f"{prefix}{k}"] = v
    return flat


def _ckpt_step(path: Path) -> int | str:
    try:
        from spa_lite.utils.io import safe_torch_load

        return int(safe_torch_load(path, "checkpoint")["step"])
    except Exception:
        return "unknown"


__all__ = ["train", "save_snapshot", "snapshot_dir", "SNAPSHOTS", "config_differences", "NonFiniteLossError", "write_metrics", "METRICS_NAME"]
