"""The pre-training config tree and its presets: one dataclass per part, each field declared once.

::

    PretrainConfig
    ├── encoder: EncoderConfig                      (model/encoder.py)
    ├── model:   SPAConfig                          (model/spa.py)
    │            ├── render: RenderConfig           (render/neus.py)
    │            └── loss:   LossConfig             (losses.py)
    │        |   MAEConfig                          (model/mae.py)
│        |   SupConfig                          (model/supervised.py: positive controls)
    │        |   None                               (random init: nothing is trained)
    └── train:   TrainConfig                        (train/config.py)

The method is the model's type (``cfg.method``). ``PRESETS`` holds whole trees named
``<method>-<encoder preset>`` (``spa-tiny``, ``spa-vit-b``, ``mae-tiny``, ``random-vit-l``, …): the CPU
sizes at ``tiny``/``small``, the paper's (Sec. 2, App. E.2) at ``vit-b``/``vit-l``. A run is a preset
with overrides: dotted paths (``"model.loss.depth_loss"``) or a leaf's bare name where it is unique in
the tree (``"depth_loss"``), in the Python API, the notebooks, the sweeps and the study alike; on the
command line the same paths are flags (``python -m spa_lite.pretrain spa-tiny --model.loss.no-depth-loss``).
The resolved tree is saved in the run folder (``config.json``) and read back by :func:`from_run_config`,
which also migrates the flat layout older runs and the shipped cards were written in.
"""
from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping

from spa_lite.losses import LossConfig
from spa_lite.model.encoder import ENCODER_PRESETS, LEGACY_ENCODER_KEYS, EncoderConfig
from spa_lite.model.mae import MAEConfig
from spa_lite.model.spa import SPAConfig
from spa_lite.model.supervised import SupConfig
from spa_lite.render.neus import RenderConfig
from spa_lite.train.config import TrainConfig
from spa_lite.utils.config import from_dict, resolve_key, with_overrides
from spa_lite.utils.validate import check_choice, check_range

METHODS = ("spa", "mae", "random", "sup")  # sup: the supervised positive controls (issue 26)
SIZES = tuple(ENCODER_PRESETS)  # encoder presets: tiny, small, vit-b, vit-l


@dataclass
class PretrainConfig:
    """A whole pre-training run: the encoder, the method's model (its type is the method) and the
    optimisation. Defaults = the ``spa-tiny`` preset."""

    encoder: EncoderConfig = field(default_factory=EncoderConfig)  # the ViT being pre-trained
    model: SPAConfig | MAEConfig | SupConfig | None = field(default_factory=SPAConfig)  # the method (None = random init)
    train: TrainConfig = field(default_factory=TrainConfig)  # optimiser, schedule, EMA, checkpoints

    def __post_init__(self) -> None:
        for name, cls in (("encoder", EncoderConfig), ("train", TrainConfig)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name}={getattr(self, name)!r} must be a {cls.__name__}")
        if not (self.model is None or isinstance(self.model, (SPAConfig, MAEConfig, SupConfig))):
            raise ValueError(f"model={self.model!r} must be an SPAConfig, an MAEConfig, a SupConfig or None (random init)")

    @property
    def method(self) -> str:
        if isinstance(self.model, SupConfig):
            return "sup"
        return "spa" if isinstance(self.model, SPAConfig) else "mae" if isinstance(self.model, MAEConfig) else "random"


# ----------------------------------------------------------------------------- presets
# The paper's SPA sizes (Sec. 2, App. E.2: 128×128×32 volume, 8 heads × 5 points, 512 rays of 72 + 24 samples,
# RADIO's 1280 semantic channels); the defaults of SPAConfig are the CPU sizes.
_SPA_PAPER = SPAConfig(grid_x=128, grid_y=128, grid_z=32, volume_dim=64, feature_dim=64, upsample_hidden=128,
                       attn_heads=8, attn_points=5, head_hidden=64, semantic_dim=1280, rays_per_view=512,
                       render=RenderConfig(n_samples=72, n_importance=24))
_SPA = {"tiny": SPAConfig(), "small": SPAConfig(), "vit-b": _SPA_PAPER, "vit-l": _SPA_PAPER}
# MAE's decoder per size (MAE paper's ViT-B/L decoder: 512 wide, 8 deep, 16 heads).
_MAE = {"tiny": MAEConfig(decoder_embed_dim=128, decoder_depth=2, decoder_num_heads=4),
        "small": MAEConfig(decoder_embed_dim=256, decoder_depth=4, decoder_num_heads=8),
        "vit-b": MAEConfig(decoder_embed_dim=512, decoder_depth=8, decoder_num_heads=16),
        "vit-l": MAEConfig(decoder_embed_dim=512, decoder_depth=8, decoder_num_heads=16)}
# The positive controls' head is the same at every size (it is scaffolding, never released).
_SUP = {size: SupConfig() for size in SIZES}
# Optimisation per size: tiny fits minutes on 2 CPU cores; vit-b/l follow the paper per GPU (batch 2 ×
# 8 accumulation steps; lr scaled down from 8e-4 for a single GPU's batch of 16).
_TRAIN = {"tiny": TrainConfig(),
          "small": TrainConfig(steps=5000, batch_size=2, grad_accum=2, lr=5e-4, ckpt_every=250),
          "vit-b": TrainConfig(steps=20000, batch_size=2, grad_accum=8, lr=1e-4, ckpt_every=500),
          "vit-l": TrainConfig(steps=20000, batch_size=2, grad_accum=8, lr=1e-4, ckpt_every=500)}

PRESETS: dict[str, PretrainConfig] = {
    f"{method}-{size}": PretrainConfig(encoder=EncoderConfig(**ENCODER_PRESETS[size]),
                                       model={"spa": _SPA, "mae": _MAE, "random": {}, "sup": _SUP}[method].get(size),
                                       train=_TRAIN[size])
    for method in METHODS for size in SIZES
}
PRESET_DESCRIPTIONS = {
    name: {"spa": "SPA: volume rendering of colour, depth and semantics", "mae": "MAE: masked-patch pixel reconstruction",
           "random": "random init: the seeded, untrained encoder",
               "sup": "positive control: supervised 3D labels (model.target depth|xyz); a calibrator, not a method"}[cfg.method]
          + f"; {name.split('-', 1)[1]} encoder" + (" (paper sizes)" if name.endswith(("vit-b", "vit-l")) else " (CPU sizes)")
    for name, cfg in PRESETS.items()
}


def preset_name(method: str, size: str) -> str:
    check_choice("method", method, METHODS)
    check_choice("preset", size, SIZES)
    return f"{method}-{size}"


def make_config(method: str = "spa", size: str = "tiny", overrides: Mapping[str, Any] | None = None) -> PretrainConfig:
    """Preset ``<method>-<size>`` with ``overrides`` (dotted paths or unique bare names) applied.

    A key only another method's tree has raises naming that method. ``random`` does not train: its
    ``steps`` may be any integer >= 0 (0 leaves the preset's)."""
    cfg = copy.deepcopy(PRESETS[preset_name(method, size)])
    overrides = dict(overrides or {})
    steps_key = next((k for k in overrides if k in ("steps", "train.steps")), None)
    if method == "random" and steps_key is not None:
        check_range("steps", overrides[steps_key], 0, integer=True)
        if overrides[steps_key] == 0:  # the train config keeps the preset's (a TrainConfig needs >= 1)
            del overrides[steps_key]
    for key in overrides:
        try:
            resolve_key(cfg, key, "config")
        except ValueError as e:
            owners = [m for m in METHODS if m != method and _resolves(PRESETS[f"{m}-{size}"], key)]
            if owners:
                raise ValueError(f"{key}={overrides[key]!r} applies to method {owners}, not {method!r}") from None
            raise ValueError(f"{e} for method {method!r}") from None
    return with_overrides(cfg, overrides, "config")


def _resolves(cfg: PretrainConfig, key: str) -> bool:
    try:
        resolve_key(cfg, key)
        return True
    except ValueError:
        return False


def notebook_overrides(method: str, *, mask_ratio: float, color_loss: bool, depth_loss: bool, semantic_loss: bool,
                       bounds_mode: str, batch_size: int, lr: float, init_from: str = "", layer_decay: float = 0.0,
                       options: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Notebook 01's parameters as the tree's dotted keys: the loss switches and the box only for ``spa``,
    the mask ratio for the methods that mask (``spa``, ``mae``); ``options`` (any keys) go on top."""
    over: dict[str, Any] = {"train.batch_size": batch_size, "train.lr": lr}
    if method in ("spa", "mae"):
        over["model.mask_ratio"] = mask_ratio
    if method == "spa":
        over.update({"model.loss.color_loss": color_loss, "model.loss.depth_loss": depth_loss,
                     "model.loss.semantic_loss": semantic_loss, "model.bounds_mode": bounds_mode})
    if init_from:
        over["train.init_from"] = str(init_from)
    if layer_decay:
        over["train.layer_decay"] = layer_decay
    return {**over, **dict(options or {})}


# ----------------------------------------------------------------------------- to / from config.json
def to_dict(cfg: PretrainConfig) -> dict[str, Any]:
    """The tree as plain JSON types, with its method (the run folder's ``config.json`` sections)."""
    import json

    tree = json.loads(json.dumps(dataclasses.asdict(cfg), default=str))
    return {"method": cfg.method, **tree}


_RENDER_FIELDS = {f.name for f in dataclasses.fields(RenderConfig)}
_LOSS_FIELDS = {f.name for f in dataclasses.fields(LossConfig)}


def _migrate_spa(model: dict[str, Any]) -> dict[str, Any]:
    """A flat SPA config (before the render / loss sub-configs) → the nested layout; nested passes through."""
    model = dict(model)
    render = dict(model.pop("render", {}) or {})
    loss = dict(model.pop("loss", {}) or {})
    for k in list(model):
        if k in _RENDER_FIELDS:
            render[k] = model.pop(k)
        elif k in _LOSS_FIELDS:
            loss[k] = model.pop(k)
    return {**model, "render": render, "loss": loss}


def from_run_config(run_config: Mapping[str, Any]) -> PretrainConfig:
    """The tree a run folder's ``config.json`` (or a release card's ``config``) describes.

    Older layouts are migrated: SPA's flat render / loss fields move into ``model.render`` /
    ``model.loss``; the encoder's ``mask_ratio`` (now only the method's) is dropped, and an MAE config
    that deferred to it (``mask_ratio: null``) gets its value."""
    method = run_config.get("method")
    check_choice("method", method, METHODS)
    encoder = dict(run_config["encoder"])
    legacy_mask = encoder.get("mask_ratio")
    encoder = {k: v for k, v in encoder.items() if k not in LEGACY_ENCODER_KEYS}
    model_dict = run_config.get("model")
    if method == "spa":
        model = from_dict(SPAConfig, _migrate_spa(model_dict), "model")
    elif method == "mae":
        model_dict = dict(model_dict)
        if model_dict.get("mask_ratio") is None:
            model_dict["mask_ratio"] = legacy_mask if legacy_mask is not None else MAEConfig.mask_ratio
        model = from_dict(MAEConfig, model_dict, "model")
    elif method == "sup":
        model = from_dict(SupConfig, model_dict, "model")
    else:
        model = None
    return PretrainConfig(encoder=from_dict(EncoderConfig, encoder, "encoder"), model=model,
                          train=from_dict(TrainConfig, run_config["train"], "train"))


__all__ = ["PretrainConfig", "PRESETS", "PRESET_DESCRIPTIONS", "METHODS", "SIZES", "preset_name", "make_config", "notebook_overrides",
           "to_dict", "from_run_config"]
