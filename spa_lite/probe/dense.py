"""Dense 3D probes after probe3d (El Banani et al., CVPR 2024): depth and surface normals from frozen
patch features, on held-out scenes of any family (issue 26).

Protocol (probe3d's, at lite scale; what differs is said):

- **Features**: the frozen encoder's patch tokens as a map [D, H/P, W/P] per view (no [CLS]), the
  same images the data folder holds (``image_size`` resizes them); standardised per channel with
  the probe-fit split's statistics.
- **Heads** (``head``): ``linear`` — one linear map per token to its P×P pixels' outputs (a 1×1 conv
  then a pixel-shuffle: linear in the features, and able to place a value at any pixel of its patch);
  ``dpt`` — the small DPT-style head of the positive controls (:class:`spa_lite.model.supervised.
  DenseHead`: two 3×3 convs on the token grid, then the pixel-shuffle). probe3d's DPT is multi-scale,
  over four encoder layers; ours reads the last layer only.
- **Targets**: ``depth`` — log z-depth, trained with the scale-invariant log loss (λ = 0.5, probe3d's;
  at λ = 1 a perfectly informative synthetic encoder overfitted its fit images, measured) and
  scored **scale-invariantly**: each image's prediction is scaled by median(true) / median(pred) over
  its valid pixels, then AbsRel = mean |d̂ − d| / d and δ₁ = share of pixels with max(d̂/d, d/d̂) <
  1.25. ``normals`` — camera-frame unit normals from the depth map
  (:func:`spa_lite.data.surface.normals_from_depth`), trained with 1 − cos, scored by the mean angular
  error and the shares within 11.25° / 22.5° / 30°.
- **Splits**: the data folder's ``val`` split is held out (scored); its ``train`` split is cut into
  fit scenes and the last 10 % as validation scenes: the epoch with the best validation *metric*
  (AbsRel or mean angle, what is reported; the loss's scale term made the validation loss a poor guide,
  measured) is kept, the untrained start — the constant map — among them; patience 10 after a 2-epoch start.
  The learning rate is chosen from one grid for every row (1e-3, 1e-2) by the same validation metric.
- **Start**: every head's last layer starts at zero on top of the **best constant map** of the fit
  images (:func:`constant_map`: each pixel's mean scale-free log depth, or mean normal — the image
  prior "the floor is below"), so a probe is that map plus what the features add.
- **Rows**: every table carries controls — ``constant`` (the best constant map itself, no probe),
  ``noise`` (N(0, 1) features, 192 channels), ``pixels`` (each patch's raw P·P·3 pixels as its
  feature) — beside the encoders; paired differences are bootstrapped over held-out **scenes** and
  Holm-corrected over the table. A fit whose **training** loss stays above 90 % of the constant's is
  marked ``fit: failed`` and gets no verdict (the same rule as the pose probe,
  :func:`spa_lite.probe.protocol.fit_status`).

Layout of ``out`` for several rows: ``out/<row>__<task>__<head>/result.json`` and ``images.csv`` (one
row per held-out image and its per-image metrics), plus ``out/summary.csv`` and
``out/differences.csv``. A rerun skips finished rows whose parameters match.
"""
from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd
import torch
import torch.nn as nn
import torch.nn.functional as F

from spa_lite.data.surface import angular_error_deg, normals_from_depth
from spa_lite.model.supervised import DenseHead, si_log_loss
from spa_lite.probe.train import BestEpoch
from spa_lite.stats import add_holm, bootstrap_ci, paired_difference, verdict
from spa_lite.utils.progress import progress as tqdm
from spa_lite.utils.validate import check_choice, check_range

TASKS = ("depth", "normals")
HEADS = ("linear", "dpt")
DENSE_CONTROLS = ("constant", "noise", "pixels")
CONTROL_PREFIX = "control:"
NOISE_CHANNELS = 192
CONTROL_PATCH = 8  # the controls' patch side (the tiny ViT's)
FIT_MARGIN = 0.9
# Per task: the metrics, which one decides (lower is better unless said), and the direction of each.
METRICS = {"depth": {"abs_rel": True, "delta1": False},
           "normals": {"angle_deg": True, "within_11.25": False, "within_22.5": False, "within_30": False}}
PRIMARY = {"depth": "abs_rel", "normals": "angle_deg"}
# the dense instrument's probe set (scripts/instrument_runs.py, scripts/ablation_runs.py): scenes of every family at a
# seed no release or ablation point trains on (they use seed 0); ``scenes`` 200 is the default set, 1000 the large one
INSTRUMENT_DATA = dict(mix={"rooms": 0.25, "tabletop": 0.25, "objects": 0.25, "metaworld": 0.25}, scenes=200, views=4,
                       size=64, seed=7)
SI_LAMBDA = 0.5  # the depth probe's scale-invariant log loss weight (probe3d's and Eigen et al.'s)


@dataclass
class DenseProbeConfig:
    """Optimisation of a dense probe head."""

    epochs: int = 60  # cap; the best validation epoch is kept
    batch_size: int = 16  # images per step
    lr: float = 1e-2  # AdamW learning rate (constant) when lr_grid is None; at 1e-3 a perfectly informative
    # synthetic encoder had not fitted by epoch 40
    lr_grid: tuple[float, ...] | None = (1e-3, 1e-2)  # learning rates tried, the best by the validation metric
    weight_decay: float = 1e-4  # AdamW weight decay
    hidden: int = 64  # channels of the dpt head
    patience: int = 10  # epochs without validation improvement before stopping (after min_epochs)
    min_epochs: int = 2  # epochs before the patience counter starts
    val_fraction: float = 0.1  # share of training scenes held out for the best-epoch choice

    def __post_init__(self) -> None:
        check_range("epochs", self.epochs, 1, integer=True)
        check_range("batch_size", self.batch_size, 1, integer=True)
        check_range("lr", self.lr, 0.0, lo_inclusive=False)
        check_range("weight_decay", self.weight_decay, 0.0)
        check_range("hidden", self.hidden, 1, integer=True)
        check_range("patience", self.patience, 1, integer=True)
        check_range("min_epochs", self.min_epochs, 0, integer=True)
        check_range("val_fraction", self.val_fraction, 0.0, 0.5, lo_inclusive=False, hi_inclusive=False)
        if self.lr_grid is not None:
            self.lr_grid = tuple(self.lr_grid)
            if not self.lr_grid:
                raise ValueError("lr_grid=() must hold at least one learning rate, or be None")
            for v in self.lr_grid:
                check_range("lr_grid", v, 0.0, lo_inclusive=False)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["lr_grid"] = list(self.lr_grid) if self.lr_grid is not None else None
        return d


# ----------------------------------------------------------------------------- features
def is_dense_control(spec) -> bool:
    return isinstance(spec, str) and spec.startswith(CONTROL_PREFIX)


def parse_dense_control(spec: str) -> str:
    kind = str(spec)[len(CONTROL_PREFIX):] if str(spec).startswith(CONTROL_PREFIX) else str(spec)
    check_choice("control", kind, DENSE_CONTROLS)
    return kind


def _patchify_pixels(rgb: torch.Tensor, p: int) -> torch.Tensor:
    """[N, 3, H, W] → [N, 3·P·P, H/P, W/P]: each patch's raw pixels as its feature."""
    return F.pixel_unshuffle(rgb, p)


@torch.no_grad()
def dense_inputs(source, dataset, image_size: int | None = None, batch_size: int = 16,
                 progress: bool = True, noise_seed: int = 0) -> dict:
    """Per-view feature maps and targets of every view of a dataset.

    ``source``: an encoder (``forward_features`` → patch tokens on a square grid) or a control name.
    Returns ``maps`` [N, C, h, w] float32, ``depth`` [N, H, W], ``K`` [N, 3, 3], ``scene_id`` (list, N).
    """
    if len(dataset) == 0:
        raise ValueError("dataset is empty: nothing to probe")
    control = parse_dense_control(source) if isinstance(source, str) else None
    gen = torch.Generator().manual_seed(noise_seed)
    encoder = None if control is not None else source
    if encoder is not None:
        was = encoder.training
        encoder.eval()
        first = next(encoder.parameters(), None)  # a parameter-free encoder (a fixed transform) runs on the CPU
        device = first.device if first is not None else torch.device("cpu")
    maps, depth, K, scenes = [], [], [], []
    try:
        idx = list(range(len(dataset)))
        for i0 in tqdm(range(0, len(idx), batch_size), desc="dense features", disable=not progress, leave=False):
            samples = [dataset[i] for i in idx[i0:i0 + batch_size]]
            rgb = torch.cat([s["rgb"] for s in samples]).float()  # [B·V, 3, H, W]
            for s in samples:
                depth.append(s["depth"].float())
                K.append(s["K"].float())
                scenes += [str(s["scene_id"])] * s["rgb"].shape[0]
            if control == "pixels":
                maps.append(_patchify_pixels(rgb, CONTROL_PATCH))
            elif control in ("noise", "constant"):
                h, w = rgb.shape[-2] // CONTROL_PATCH, rgb.shape[-1] // CONTROL_PATCH
                c = NOISE_CHANNELS if control == "noise" else 1
                maps.append(torch.randn(rgb.shape[0], c, h, w, generator=gen) if control == "noise"
                            else torch.zeros(rgb.shape[0], c, h, w))
            else:
                img = rgb.to(device)
                if image_size is not None and img.shape[-1] != image_size:
                    img = F.interpolate(img, size=(image_size, image_size), mode="bilinear", align_corners=False)
                tok = encoder.forward_features(img)["patch_tokens"].float()  # [B, T, D]
                b, t, d = tok.shape
                side = math.isqrt(t)
                if side * side != t:
                    raise ValueError(f"patch tokens={t} do not form a square grid; allowed: square images")
                maps.append(tok.transpose(1, 2).reshape(b, d, side, side).cpu())
    finally:
        if encoder is not None:
            encoder.train(was)
    return {"maps": torch.cat(maps), "depth": torch.cat(depth), "K": torch.cat(K), "scene_id": scenes}


# ----------------------------------------------------------------------------- heads, losses, metrics
class LinearDenseHead(nn.Module):
    """A linear map per token to its P×P pixels' ``out_channels`` values (1×1 conv + pixel-shuffle)."""

    def __init__(self, dim: int, out_channels: int, patch: int) -> None:
        super().__init__()
        self.patch = patch
        self.proj = nn.Conv2d(dim, out_channels * patch * patch, 1)

    def forward(self, maps: torch.Tensor) -> torch.Tensor:
        return F.pixel_shuffle(self.proj(maps), self.patch)


class _GridDPT(nn.Module):
    def __init__(self, dim: int, hidden: int, out_channels: int, patch: int) -> None:
        super().__init__()
        self.head = DenseHead(dim, hidden, out_channels, patch)

    def forward(self, maps: torch.Tensor) -> torch.Tensor:
        b, d, h, w = maps.shape
        return self.head(maps.flatten(2).transpose(1, 2), (h, w))


def make_head(head: str, dim: int, task: str, patch: int, hidden: int = 64) -> nn.Module:
    """A head whose last layer starts at zero, so a probe starts at the best constant map
    (:class:`ResidualProbe`) and its training can only move away from it where the features help."""
    check_choice("head", head, HEADS)
    check_choice("task", task, TASKS)
    out = 1 if task == "depth" else 3
    h = LinearDenseHead(dim, out, patch) if head == "linear" else _GridDPT(dim, hidden, out, patch)
    last = h.proj if head == "linear" else h.head.net[-1]
    nn.init.zeros_(last.weight)
    nn.init.zeros_(last.bias)
    return h


def constant_map(task: str, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """The best constant map [C, H, W] of the fit images: the **constant** control and every probe's
    starting point. depth: each pixel's mean of log depth over the images where it is valid (the
    offset included: at λ < 1 the loss charges it, and a head must not win by learning it from noise);
    normals: each pixel's mean normal. Pixels never valid: the mean over all valid pixels (depth), 0 (normals)."""
    v = valid.double()
    cnt = v.sum(0)
    if task == "depth":
        logd = torch.log(target.double().clamp_min(1e-6)) * v
        overall = logd.sum() / v.sum().clamp_min(1)
        return torch.where(cnt > 0, logd.sum(0) / cnt.clamp_min(1), overall)[None].float()
    cnt = cnt.clamp_min(1)
    mean = (target.double() * v[..., None]).sum(0) / cnt[..., None]
    return mean.movedim(-1, 0).float()


class ResidualProbe(nn.Module):
    """The best constant map with a learnt gain plus a head's output: ``gain · prior + head(maps)``.

    The gain starts at 1 (the probe starts at the constant) and lets a head whose features carry the
    target by themselves drop the prior, which a translation-equivariant head could not undo."""

    def __init__(self, head: nn.Module, prior: torch.Tensor) -> None:
        super().__init__()
        self.head = head
        self.register_buffer("prior", prior)
        self.gain = nn.Parameter(torch.ones(1))

    def forward(self, maps: torch.Tensor) -> torch.Tensor:
        out = self.head(maps)
        if out.shape[-2:] != self.prior.shape[-2:]:
            out = F.interpolate(out, size=self.prior.shape[-2:], mode="bilinear", align_corners=False)
        return self.gain * self.prior[None] + out


def _targets(task: str, depth: torch.Tensor, K: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(target, valid) per pixel: depth [N, H, W] and depth > 0, or normals [N, H, W, 3] and their validity."""
    if task == "depth":
        return depth, depth > 0
    return normals_from_depth(depth, K)


def _predict(model: nn.Module, maps: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    return model(maps)  # a ResidualProbe: already at the targets' size


def dense_loss(task: str, out: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Training loss of head output [B, C, H, W]: scale-invariant log loss (depth) or mean 1 − cos (normals)."""
    if task == "depth":
        return si_log_loss(out[:, 0], torch.where(valid, target, torch.zeros_like(target)), SI_LAMBDA)
    n = F.normalize(out.movedim(1, -1), dim=-1)
    cos = (n * target).sum(-1)
    return ((1 - cos) * valid).sum() / valid.sum().clamp_min(1)


def image_metrics(task: str, out: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> dict[str, np.ndarray]:
    """Per-image metrics [N] (images without a valid pixel give NaN)."""
    n_img = out.shape[0]
    res = {k: np.full(n_img, np.nan) for k in METRICS[task]}
    for i in range(n_img):
        v = valid[i]
        if not bool(v.any()):
            continue
        if task == "depth":
            d = target[i][v].double()
            p = torch.exp(out[i, 0][v].double())
            p = p * (d.median() / p.median().clamp_min(1e-12))  # scale-invariant: median scaling
            res["abs_rel"][i] = float(((p - d).abs() / d).mean())
            res["delta1"][i] = float((torch.maximum(p / d, d / p) < 1.25).double().mean())
        else:
            ang = angular_error_deg(out[i].movedim(0, -1)[v].double(), target[i][v].double())
            res["angle_deg"][i] = float(ang.mean())
            for t in (11.25, 22.5, 30):
                res[f"within_{t:g}"][i] = float((ang < t).double().mean())
    return res


def _split_fit_val(scene_ids: list[str], val_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    from spa_lite.probe.protocol import split_scenes

    fit, val = split_scenes(scene_ids, val_fraction)
    val = set(val)
    rows = np.arange(len(scene_ids))
    is_val = np.array([s in val for s in scene_ids])
    return rows[~is_val], rows[is_val]


def _loss_of(model, task, maps, target, valid, size, batch_size) -> float:
    model.eval()
    with torch.no_grad():
        tot, n = 0.0, 0
        for i in range(0, maps.shape[0], batch_size):
            sl = slice(i, i + batch_size)
            out = _predict(model, maps[sl], size)
            tot += float(dense_loss(task, out, target[sl], valid[sl])) * out.shape[0]
            n += out.shape[0]
    return tot / max(n, 1)


def _val_score(model, task, maps, target, valid, size, batch_size) -> float:
    """The validation split's primary metric (AbsRel after median scaling, or the mean angle): what
    the probe is scored on, so the kept epoch is the best one by the reported number."""
    model.eval()
    with torch.no_grad():
        per = image_metrics(task, _predict_all(model, maps, size, batch_size), target, valid)[PRIMARY[task]]
    return float(np.nanmean(per)) if np.isfinite(per).any() else math.inf


def fit_dense(maps: torch.Tensor, target: torch.Tensor, valid: torch.Tensor, task: str, head: str, patch: int,
              cfg: DenseProbeConfig, seed: int = 0, val: tuple | None = None, progress: bool = True
              ) -> tuple[nn.Module, dict]:
    """Fit a head on standardised maps [N, C, h, w] → targets; returns (head, info) with the best
    validation epoch's weights (the last epoch without ``val``)."""
    size = tuple(target.shape[1:3])
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = ResidualProbe(make_head(head, maps.shape[1], task, patch, cfg.hidden),
                              constant_map(task, target, valid))
    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    info = {"epochs_run": 0, "best_epoch": cfg.epochs, "train_loss": [], "val_score": []}
    tracker = BestEpoch(cfg.patience, cfg.min_epochs)
    if val is not None:  # the start (the best constant map) is a candidate: a probe never ends worse than it
        tracker.offer(0, _val_score(model, task, *val, size, cfg.batch_size), model)
    n = maps.shape[0]
    for epoch in tqdm(range(cfg.epochs), desc=f"dense {task} {head}", disable=not progress, leave=False):
        model.train()
        perm = torch.randperm(n, generator=gen)
        tot = 0.0
        for i in range(0, n, cfg.batch_size):
            j = perm[i:i + cfg.batch_size]
            loss = dense_loss(task, _predict(model, maps[j], size), target[j], valid[j])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            tot += float(loss.detach()) * len(j)
        info["train_loss"].append(tot / n)
        info["epochs_run"] = epoch + 1
        if val is not None:
            v = _val_score(model, task, *val, size, cfg.batch_size)
            info["val_score"].append(v)
            tracker.offer(epoch + 1, v, model)
            if tracker.exhausted:
                break
    if val is None:
        info["best_epoch"] = info["epochs_run"]
    else:
        info["best_epoch"] = tracker.epoch if tracker.epoch is not None else cfg.epochs
        tracker.restore(model)
    model.eval()
    return model, info


def _predict_all(model, maps, size, batch_size: int = 32) -> torch.Tensor:
    with torch.no_grad():
        return torch.cat([_predict(model, maps[i:i + batch_size], size) for i in range(0, maps.shape[0], batch_size)])


# ----------------------------------------------------------------------------- one row
def _row_name(source, name: str | None) -> str:
    if name:
        return name
    if isinstance(source, str):
        return source if not is_dense_control(source) else f"control:{parse_dense_control(source)}"
    return type(source).__name__


def run_dense_probe(encoder, data, out: str | os.PathLike, task: str = "depth", head: str = "linear",
                    cfg: DenseProbeConfig | None = None, seed: int = 0, image_size: int | None = None,
                    name: str | None = None, n_boot: int = 2000, progress: bool = True,
                    shared: dict | None = None) -> dict:
    """Probe one frozen encoder (spec or module) or a control (``control:constant|noise|pixels``) for
    ``task`` with ``head``; writes ``out/result.json`` and ``out/images.csv``; returns the result.

    ``shared``: a dict kept across calls for the *same* encoder, data and ``image_size`` (as
    :func:`run_dense_probes` does for a row's tasks and heads): the loaded encoder, the splits and the
    extracted feature maps are reused from it instead of being made again."""
    from spa_lite.probe.features import encoder_fingerprint
    from spa_lite.probe.run import load_splits, resolve_encoder
    from spa_lite.utils.env import environment_info
    from spa_lite.utils.io import atomic_write_csv, atomic_write_json, read_json

    check_choice("task", task, TASKS)
    check_choice("head", head, HEADS)
    check_range("seed", seed, 0, integer=True)
    check_range("n_boot", n_boot, 100, integer=True)
    cfg = cfg or DenseProbeConfig()
    control = parse_dense_control(encoder) if is_dense_control(encoder) else None
    shared = {} if shared is None else shared
    if "splits" not in shared:
        shared["splits"] = load_splits(data)
    train_ds, held_ds, data_key = shared["splits"]
    if control is not None:
        source, label, enc_sha = f"control:{control}", _row_name(encoder, name), None
    else:
        if "encoder" not in shared:
            module, spec = resolve_encoder(encoder)
            shared["encoder"] = (module, spec, encoder_fingerprint(module))
        module, spec, enc_sha = shared["encoder"]
        source, label = module, name or spec
    params = {"encoder_sha256": enc_sha, "control": control, "data_fingerprint": data_key, "task": task,
              "head": head, "probe": cfg.to_dict(), "seed": seed, "image_size": image_size, "n_boot": n_boot}
    out = Path(out)
    if (out / "result.json").is_file() and (out / "images.csv").is_file():
        saved = read_json(out / "result.json")
        if saved.get("params") == params:
            return saved
    if "inputs" not in shared:
        shared["inputs"] = {k: dense_inputs(source, ds, image_size, progress=progress) for k, ds in
                            (("train", train_ds), ("heldout", held_ds))}
    inputs = shared["inputs"]
    fit_rows, val_rows = _split_fit_val(inputs["train"]["scene_id"], cfg.val_fraction)
    maps_tr = inputs["train"]["maps"]
    mu = maps_tr[fit_rows].mean(dim=(0, 2, 3), keepdim=True)
    sd = maps_tr[fit_rows].std(dim=(0, 2, 3), keepdim=True)
    sd = torch.where(sd > 1e-6 * sd.max().clamp_min(1e-30), sd, torch.ones_like(sd))
    std = {k: (v["maps"] - mu) / sd for k, v in inputs.items()}
    tg = {k: _targets(task, v["depth"], v["K"]) for k, v in inputs.items()}
    side = inputs["train"]["depth"].shape[-1]
    patch = max(1, side // maps_tr.shape[-1])

    def part(split, rows):
        return std[split][rows], tg[split][0][rows], tg[split][1][rows]

    fit_part, val_part = part("train", fit_rows), part("train", val_rows)
    size = tuple(fit_part[1].shape[1:3])
    if control == "constant":  # no probe: the best constant map itself
        model = ResidualProbe(make_head("linear", maps_tr.shape[1], task, patch), constant_map(task, *fit_part[1:]))
        info = {"epochs_run": 0, "best_epoch": 0, "train_loss": [], "val_score": []}
    else:
        fits = []
        for lr in cfg.lr_grid or (cfg.lr,):  # one grid for every row; the best validation metric wins
            c = DenseProbeConfig(**{**cfg.to_dict(), "lr": lr, "lr_grid": None})
            m, inf = fit_dense(*fit_part, task, head, patch, c, seed=seed, val=val_part, progress=progress)
            fits.append((_val_score(m, task, *val_part, size, cfg.batch_size), lr, m, inf))
        _, lr, model, info = min(fits, key=lambda f: f[0])
        info = {**info, "lr": lr, "grid": [{"lr": f[1], "val_score": f[0]} for f in fits]}
    # the fit check's reference: the best constant map's training loss
    const = ResidualProbe(make_head("linear", 1, task, patch), constant_map(task, *fit_part[1:]))
    zeros = torch.zeros(len(fit_rows), 1, *maps_tr.shape[-2:])
    train_loss = _loss_of(model, task, *fit_part, size, cfg.batch_size)
    const_loss = _loss_of(const, task, zeros, fit_part[1], fit_part[2], size, cfg.batch_size)
    ratio = train_loss / max(const_loss, 1e-12)
    fit = ({"fit": "n/a", "ratio": None, "rule": "no probe: the constant itself"} if control == "constant" else
           {"fit": "failed" if ratio > FIT_MARGIN else "ok", "ratio": ratio, "margin": FIT_MARGIN,
            "rule": f"failed when the training loss > {FIT_MARGIN:g} x the best constant's training loss"})
    pred = _predict_all(model, std["heldout"], size)
    per = image_metrics(task, pred, *tg["heldout"])
    frame = pd.DataFrame({"row": label, "image": np.arange(pred.shape[0]), "scene_id": inputs["heldout"]["scene_id"],
                          **per})
    frame = frame.dropna()
    intervals = {m: bootstrap_ci(frame[m].to_numpy(), groups=frame["scene_id"].to_numpy(), n_boot=n_boot).as_dict()
                 for m in METRICS[task]}
    result = {"row": label, "task": task, "head": head, "params": params, "interval": intervals,
              "fit": fit, "train_loss": train_loss, "constant_train_loss": const_loss, "epochs": info,
              "n_images": int(len(frame)), "n_scenes": int(frame["scene_id"].nunique()),
              "feature_channels": int(maps_tr.shape[1]), "patch": patch, "folder": out.name,
              "environment": environment_info()}
    atomic_write_csv(out / "images.csv", frame)
    atomic_write_json(out / "result.json", result)
    return result


# ----------------------------------------------------------------------------- several rows
def run_dense_probes(encoders: Sequence, data, out: str | os.PathLike, tasks: Sequence[str] = TASKS,
                     heads: Sequence[str] = ("linear",), controls: Sequence[str] = DENSE_CONTROLS,
                     **kwargs) -> list[dict]:
    """Every (row, task, head), controls first; writes ``out/summary.csv`` and ``out/differences.csv``."""
    from spa_lite.probe.run import slug
    from spa_lite.utils.io import atomic_write_csv

    for t in tasks:
        check_choice("tasks", t, TASKS)
    for h in heads:
        check_choice("heads", h, HEADS)
    rows = [f"control:{parse_dense_control(c)}" for c in controls] + list(encoders)
    if not rows:
        raise ValueError("encoders=[] and controls=[]: nothing to probe")
    results = []
    for r in rows:
        shared: dict = {}  # one encoder load and one feature extraction per row, for all its tasks and heads
        for t in tasks:
            for h in heads:
                results.append(run_dense_probe(r, data, Path(out) / f"{slug(str(r))}__{t}__{h}", task=t, head=h,
                                               shared=shared, **kwargs))
    atomic_write_csv(Path(out) / "summary.csv", dense_table(results))
    atomic_write_csv(Path(out) / "differences.csv", dense_differences(out, results))
    return results


def dense_table(results: Sequence[dict], digits: int = 3) -> pd.DataFrame:
    """One row per (row, task, head): each metric's held-out estimate [95 % interval over scenes] and the fit."""
    out = []
    for r in results:
        row = {"row": r["row"], "task": r["task"], "head": r["head"], "fit": r["fit"]["fit"]}
        for m, iv in r["interval"].items():
            row[m] = f"{iv['estimate']:.{digits}f} [{iv['lo']:.{digits}f}, {iv['hi']:.{digits}f}]"
        row["scenes"] = r["n_scenes"]
        out.append(row)
    return pd.DataFrame(out)


def dense_differences(out: str | os.PathLike, results: Sequence[dict], against: Sequence[str] | None = None,
                      n_boot: int = 2000) -> pd.DataFrame:
    """Paired differences of each (task, head)'s primary metric between rows on the same held-out images,
    bootstrapped over scenes; failed fits skipped; Holm over the whole table. ``against``: compare every
    row with these rows only (default: every pair)."""
    by = {}
    for r in results:
        folder = Path(out) / r["folder"]
        by.setdefault((r["task"], r["head"]), []).append((r, pd.read_csv(folder / "images.csv", dtype={"scene_id": str})))
    rows = []
    for (task, head), items in by.items():
        m = PRIMARY[task]
        lower = METRICS[task][m]
        for i, (ra, fa) in enumerate(items):
            for rb, fb in items[i + 1:]:
                if against is not None and ra["row"] not in against and rb["row"] not in against:
                    continue
                j = fa.merge(fb, on=["image", "scene_id"], suffixes=("_a", "_b"))
                if len(j) != len(fa) or len(j) != len(fb):
                    raise ValueError(f"rows {ra['row']!r} and {rb['row']!r} were scored on different held-out images")
                d = paired_difference(j[f"{m}_a"], j[f"{m}_b"], groups=j["scene_id"].to_numpy(), n_boot=n_boot)
                failed = [x["row"] for x in (ra, rb) if x["fit"]["fit"] == "failed"]
                v = (f"skipped: {failed} did not fit its training images; no verdict" if failed
                     else verdict(d, ra["row"], rb["row"], lower_is_better=lower))
                rows.append({"task": task, "head": head, "metric": m, "a": ra["row"], "b": rb["row"],
                             "difference": d.estimate, "lo": d.lo, "hi": d.hi, "n_scenes": d.n_units,
                             "verdict": v, "p_value": None if failed else d.p_value})
    add_holm(rows)
    return pd.DataFrame(rows)


__all__ = ["INSTRUMENT_DATA", "TASKS", "HEADS", "DENSE_CONTROLS", "METRICS", "PRIMARY", "DenseProbeConfig", "dense_inputs",
           "make_head", "LinearDenseHead", "ResidualProbe", "constant_map", "dense_loss", "image_metrics", "fit_dense", "run_dense_probe",
           "run_dense_probes", "dense_table", "dense_differences", "is_dense_control", "parse_dense_control"]
