"""What a pre-training run learned: loss curves, held-out scores against a trivial baseline, pictures.

- :func:`load_run_model` rebuilds a run's full model (SPA or MAE) with its EMA weights.
- :func:`evaluate_heldout` scores it on a dataset split it was not trained on (``val``):
  SPA renders every pixel of every view (no masking) and reports PSNR over pixels with
  valid depth and depth abs-rel ``|d̂ − d| / d``; MAE reports PSNR of its reconstruction of
  the masked patches. The trivial baseline predicts each view's own mean colour (and, for
  SPA, its mean valid depth) everywhere — a bar any representation that knows geometry
  must clear, and one that uses the target view itself, so it is not a weak one.
- :func:`plot_curves`, :func:`plot_renders`, :func:`plot_reconstructions` make the figures.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import torch
from torch.utils.data import DataLoader

from spa_lite.model.encoder import EncoderConfig, ViTEncoder
from spa_lite.train.checkpoint import load_checkpoint
from spa_lite.train.loop import METRICS_NAME
from spa_lite.utils.io import read_json


def load_run_model(run_dir: str | Path, ema: bool = True) -> tuple[torch.nn.Module, dict]:
    """The run's full model in eval mode (EMA weights by default) and its resolved config."""
    run_dir = Path(run_dir)
    cfg = read_json(run_dir / "config.json")
    method = cfg["method"]
    ck = load_checkpoint(run_dir / "checkpoint.pt") if method != "random" else None
    encoder = ViTEncoder(EncoderConfig(**cfg["encoder"]))
    if method == "mae":
        from spa_lite.model.mae import MAEConfig, MAEModel

        model = MAEModel(encoder, MAEConfig(**cfg["model"]))
    elif method == "spa":
        from spa_lite.model.spa import SPAConfig, SPAModel

        model = SPAModel(encoder, SPAConfig(**cfg["model"]))
    else:
        raise ValueError(f"run {run_dir} has method={method!r}; only 'spa' and 'mae' runs have a full model")
    if ema and ck.get("model_ema") is not None:
        state = {k[len("module."):]: v for k, v in ck["model_ema"].items() if k.startswith("module.")}
    else:
        state = ck["model"]
    model.load_state_dict(state)
    return model.eval(), cfg


def plot_curves(run_dir: str | Path, smooth: int = 10) -> plt.Figure:
    """Loss terms (log scale), PSNR, depth abs-rel and lr against the step (running mean of ``smooth``)."""
    df = pd.read_csv(Path(run_dir) / METRICS_NAME)
    losses = [c for c in df.columns if c.startswith("loss")]
    panels = [("loss terms (unweighted; 'loss' = weighted total)", losses, True, "loss [-]"),
              ("PSNR on the trained rays / patches", ["metric/psnr"], False, "PSNR [dB]"),
              ("depth abs-rel on the sampled rays", ["metric/depth_abs_rel"], False, "|d̂ − d| / d [-]"),
              ("OneCycle learning rate", ["lr"], True, "lr [-]")]
    panels = [p for p in panels if any(c in df.columns for c in p[1])]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.3))
    axes = np.atleast_1d(axes)
    for ax, (title, cols, log, ylabel) in zip(axes, panels):
        for c in cols:
            if c in df.columns:
                y = df[c].rolling(max(1, smooth), min_periods=1).mean() if c != "lr" else df[c]
                ax.plot(df["step"], y, label=c.split("/")[-1])
        ax.set_xlabel("optimizer step")
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=9)
        if log:
            ax.set_yscale("log")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _psnr(mse: float) -> float:
    return -10.0 * math.log10(max(mse, 1e-10))


@torch.no_grad()
def evaluate_heldout(model: torch.nn.Module, dataset, max_samples: int | None = None, seed: int = 0,
                     chunk: int | None = None) -> dict[str, Any]:
    """Held-out scores of ``model`` and of the per-view-mean baseline (see the module docstring)."""
    from spa_lite.model.mae import MAEModel, patchify

    model.eval()
    loader = DataLoader(dataset, batch_size=1, shuffle=False)
    sums = {"sq": 0.0, "n_px": 0, "base_sq": 0.0, "absrel": 0.0, "base_absrel": 0.0, "n_d": 0, "views": 0}
    g = torch.Generator().manual_seed(seed)
    for i, batch in enumerate(loader):
        if max_samples is not None and i >= max_samples:
            break
        rgb, depth = batch["rgb"], batch["depth"]  # [1, V, 3, H, W], [1, V, H, W]
        sums["views"] += rgb.shape[1]
        if isinstance(model, MAEModel):
            images = rgb.flatten(0, 1)
            rec = model.reconstruct(images, generator=g)
            masked = rec["mask"].expand_as(images) > 0  # [V, 3, H, W]
            mean_rgb = images.mean(dim=(2, 3), keepdim=True).expand_as(images)
            sums["sq"] += float(((rec["pred"] - images)[masked] ** 2).sum())
            sums["base_sq"] += float(((mean_rgb - images)[masked] ** 2).sum())
            sums["n_px"] += int(masked.sum())
            continue
        out = model.render_images(batch, chunk=chunk)
        valid = depth > 0  # [1, V, H, W]
        v3 = valid[:, :, None].expand_as(rgb)
        n = valid.flatten(2).sum(-1).clamp(min=1)  # [1, V]
        mean_rgb = (rgb * v3).flatten(3).sum(-1) / n[..., None]  # [1, V, 3]
        mean_d = (depth * valid).flatten(2).sum(-1) / n  # [1, V]
        sums["sq"] += float(((out["rgb"].clamp(0, 1) - rgb)[v3] ** 2).sum())
        sums["base_sq"] += float(((mean_rgb[..., None, None] - rgb)[v3] ** 2).sum())
        sums["n_px"] += int(v3.sum())
        d = depth[valid]
        sums["absrel"] += float(((out["depth"][valid] - d).abs() / d).sum())
        sums["base_absrel"] += float(((mean_d[..., None, None].expand_as(depth)[valid] - d).abs() / d).sum())
        sums["n_d"] += int(valid.sum())
    res = {"views": sums["views"], "psnr": _psnr(sums["sq"] / max(1, sums["n_px"])),
           "baseline_psnr": _psnr(sums["base_sq"] / max(1, sums["n_px"]))}
    if sums["n_d"]:
        res["depth_abs_rel"] = sums["absrel"] / sums["n_d"]
        res["baseline_depth_abs_rel"] = sums["base_absrel"] / sums["n_d"]
    res["scope"] = "masked patches" if isinstance(model, MAEModel) else "all pixels with valid depth"
    return res


def _depth_img(d: torch.Tensor, vmax: float) -> np.ndarray:
    return np.clip(d.numpy() / max(vmax, 1e-6), 0, 1)


@torch.no_grad()
def plot_renders(model: torch.nn.Module, dataset, index: int = 0, max_views: int = 3,
                 chunk: int | None = None) -> plt.Figure:
    """SPA: ground truth vs rendering of RGB, depth and semantics for the views of one sample."""
    from spa_lite.data import CLASS_NAMES

    batch = next(iter(DataLoader(torch.utils.data.Subset(dataset, [index]), batch_size=1)))
    out = model.render_images(batch, chunk=chunk)
    v = min(max_views, batch["rgb"].shape[1])
    has_sem = "semantic_class" in out
    cols = ["RGB (truth)", "RGB (rendered)", "depth (truth)", "depth (rendered)"]
    if has_sem:
        cols += ["semantics (truth)", "semantics (rendered)"]
    fig, axes = plt.subplots(v, len(cols), figsize=(1.9 * len(cols), 1.95 * v + 0.4), squeeze=False)
    vmax = float(batch["depth"][0, :v].max())
    cmap = plt.get_cmap("tab20", max(len(CLASS_NAMES), 2))
    for r in range(v):
        imgs = [batch["rgb"][0, r].permute(1, 2, 0).numpy(), out["rgb"][0, r].clamp(0, 1).permute(1, 2, 0).numpy(),
                _depth_img(batch["depth"][0, r], vmax), _depth_img(out["depth"][0, r], vmax)]
        if has_sem:
            imgs += [batch["semantic"][0, r].numpy(), out["semantic_class"][0, r].numpy()]
        for c, img in enumerate(imgs):
            ax = axes[r, c]
            kw = {"cmap": "viridis", "vmin": 0, "vmax": 1} if c in (2, 3) else {}
            if c >= 4:
                kw = {"cmap": cmap, "vmin": 0, "vmax": max(len(CLASS_NAMES) - 1, 1), "interpolation": "nearest"}
            ax.imshow(img, **kw)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(cols[c], fontsize=8)
        axes[r, 0].set_ylabel(f"view {int(batch['view_ids'][0, r])}", fontsize=8)
    fig.suptitle(f"held-out scene {batch['scene_id'][0]} (depth colour scale 0–{vmax:.2f} m)", fontsize=9)
    fig.tight_layout()
    return fig


@torch.no_grad()
def plot_reconstructions(model: torch.nn.Module, dataset, index: int = 0, max_views: int = 3,
                         seed: int = 0) -> plt.Figure:
    """MAE: input, masked input and reconstruction (visible patches pasted) for one sample's views."""
    sample = dataset[index]
    images = sample["rgb"][:max_views]
    rec = model.reconstruct(images, generator=torch.Generator().manual_seed(seed))
    v = images.shape[0]
    fig, axes = plt.subplots(v, 3, figsize=(5.8, 1.95 * v + 0.4), squeeze=False)
    for r in range(v):
        masked = images[r] * (1 - rec["mask"][r])
        for c, (img, title) in enumerate([(images[r], "input"), (masked, "masked input"),
                                          (rec["pred"][r], "reconstruction")]):
            axes[r, c].imshow(img.permute(1, 2, 0).clamp(0, 1).numpy())
            axes[r, c].set_xticks([])
            axes[r, c].set_yticks([])
            if r == 0:
                axes[r, c].set_title(title, fontsize=8)
    fig.suptitle(f"held-out scene {sample['scene_id']}", fontsize=9)
    fig.tight_layout()
    return fig


__all__ = ["load_run_model", "plot_curves", "evaluate_heldout", "plot_renders", "plot_reconstructions"]
