"""Pre-train an encoder: ``python -m spa_lite.pretrain --preset tiny --method spa --data DIR --steps N --out RUN``.

Methods (Finding 5's comparison, on the same data, encoder, steps and augmentation):

- ``spa``: :class:`spa_lite.model.spa.SPAModel` — volume rendering of colour, depth, semantics;
- ``mae``: :class:`spa_lite.model.mae.MAEModel` — pixel reconstruction of masked patches;
- ``random``: no training; the run folder holds the seeded, untrained encoder, so downstream
  code treats it like the others.

Every field of the encoder, method and train configs is a flag, generated from the
dataclasses: ``--mask-ratio 0.75``, ``--depth-loss/--no-depth-loss``, ``--augment none``,
``--layer-decay none``. A field that several configs share (``mask_ratio`` in the encoder and
the MAE config) is set in all of them. Unknown keys, a field of another method, and invalid
values raise at once. The run folder (``--out``) gets ``checkpoint.pt`` (atomic),
``metrics.csv``, ``config.json`` (the resolved configs) and ``environment.json``; running
the same command again resumes from the checkpoint. Under ``torchrun --nproc_per_node N``
the same command trains with DistributedDataParallel.

Python API (for notebooks)::

    run_dir = spa_lite.pretrain.run(method="mae", preset="tiny", data=DIR, out="runs/mae", steps=500,
                                    mask_ratio=0.75)
"""
from __future__ import annotations

import argparse
import dataclasses
import inspect
import json
import os
import re
import sys
import types
import typing
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

import torch

from spa_lite.model.encoder import ENCODER_PRESETS, EncoderConfig, ViTEncoder, encoder_config, freeze
from spa_lite.model import spa
from spa_lite.model.mae import MAEConfig, MAEModel, mae_config
from spa_lite.train.config import TrainConfig, train_config
from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_json
from spa_lite.utils.validate import check_choice, check_range

METHODS = ("spa", "mae", "random")
PRESETS = tuple(ENCODER_PRESETS)
_FIXED = ("method", "preset", "data", "out", "stop_after")
# SPA's own presets are "tiny" (CPU volume, rays, samples) and "paper" (Sec. 2 / App. E.2 sizes).
SPA_PRESET_FOR = {"tiny": "tiny", "small": "tiny", "vit-b": "paper", "vit-l": "paper"}


# ----------------------------------------------------------------------------- configs
def config_classes(method: str) -> dict[str, type]:
    """The config dataclasses ``method`` uses, by section name."""
    check_choice("method", method, METHODS)
    out: dict[str, type] = {"encoder": EncoderConfig}
    if method == "mae":
        out["model"] = MAEConfig
    elif method == "spa":
        out["model"] = spa.SPAConfig
    out["train"] = TrainConfig
    return out


def _all_fields() -> dict[str, set[str]]:
    """Field name → the methods whose configs have it."""
    owners: dict[str, set[str]] = {}
    for m in METHODS:
        for cls in config_classes(m).values():
            for f in dataclasses.fields(cls):
                owners.setdefault(f.name, set()).add(m)
    return owners


def resolve_configs(method: str, preset: str = "tiny", **overrides: Any) -> dict[str, Any]:
    """Preset configs for ``method`` merged with ``overrides`` (routed by field name).

    Returns ``{"encoder": EncoderConfig, "model": MAEConfig | SPAConfig | None, "train": TrainConfig}``.
    A key no config of ``method`` has raises (naming the methods it belongs to, if any). ``random``
    does not train: its ``steps`` may be any integer >= 0 (0 leaves the preset's in the config).
    """
    check_choice("method", method, METHODS)
    check_choice("preset", preset, PRESETS)
    if method == "random" and "steps" in overrides:  # it does not train: any step count >= 0 is accepted
        check_range("steps", overrides["steps"], 0, integer=True)
        if overrides["steps"] == 0:  # the train config keeps the preset's (a TrainConfig needs >= 1)
            overrides = {k: v for k, v in overrides.items() if k != "steps"}
    classes = config_classes(method)
    routed: dict[str, dict[str, Any]] = {k: {} for k in classes}
    owners = _all_fields()
    for key, value in overrides.items():
        hit = False
        for section, cls in classes.items():
            if key in {f.name for f in dataclasses.fields(cls)}:
                routed[section][key] = value
                hit = True
        if not hit:
            if key in owners:
                raise ValueError(f"{key}={value!r} applies to method {sorted(owners[key])}, not {method!r}")
            raise ValueError(f"unknown config key {key!r}; allowed for method {method!r}: "
                             f"{sorted(f.name for c in classes.values() for f in dataclasses.fields(c))}")
    enc = encoder_config(preset, **routed["encoder"])
    if method == "mae":
        model_cfg = mae_config(preset, **routed["model"])
    elif method == "spa":
        spa_preset = preset if preset in spa.SPA_PRESETS else SPA_PRESET_FOR[preset]
        model_cfg = spa.spa_config(spa_preset, **routed["model"])
    else:
        model_cfg = None
    return {"encoder": enc, "model": model_cfg, "train": train_config(preset, **routed["train"])}


def applicable(method: str, **fields: Any) -> dict[str, Any]:
    """The subset of ``fields`` that ``method``'s configs have (for notebooks that expose, e.g., SPA's
    loss switches for every method). Keys that no method knows are kept, so they still raise."""
    classes = config_classes(method)
    mine = {f.name for c in classes.values() for f in dataclasses.fields(c)}
    known = set(_all_fields())
    return {k: v for k, v in fields.items() if k in mine or k not in known}


def build_model(method: str, cfgs: dict[str, Any]) -> torch.nn.Module:
    """The method's model at step 0, seeded by ``train.seed``: a freshly initialised encoder, or the
    EMA encoder of ``train.init_from`` (paper App. E.2: SPA starts from MAE weights)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfgs["train"].seed)
        encoder = ViTEncoder(cfgs["encoder"])
        if method == "mae":
            model = MAEModel(encoder, cfgs["model"])
        elif method == "spa":
            model = spa.SPAModel(encoder, cfgs["model"])
        else:
            model = encoder
    if cfgs["train"].init_from is not None:
        init_encoder(encoder, cfgs["train"].init_from)
    return model


def init_encoder(encoder: ViTEncoder, init_from: str) -> str:
    """Load the EMA encoder weights of run folder / checkpoint ``init_from`` into ``encoder`` (in place,
    still trainable); returns the source's weight fingerprint (sha256)."""
    from spa_lite.model.encoder import load_encoder
    from spa_lite.probe.features import encoder_fingerprint

    src = load_encoder(init_from)
    if dataclasses.asdict(src.config) != dataclasses.asdict(encoder.config):
        diff = {k: (v, getattr(encoder.config, k)) for k, v in dataclasses.asdict(src.config).items()
                if getattr(encoder.config, k) != v}
        # masking and drop-path do not change the weights' shapes; anything else must match
        shape_keys = {k for k in diff if k not in ("mask_ratio", "drop_path")}
        if shape_keys:
            raise ValueError(f"init_from={init_from!r} holds an encoder with another config "
                             f"({ {k: diff[k] for k in shape_keys} } as (source, this run)); allowed: the same preset")
    encoder.load_state_dict(src.state_dict())
    return encoder_fingerprint(src)


def _asdict(cfg) -> dict | None:
    return None if cfg is None else json.loads(json.dumps(dataclasses.asdict(cfg), default=str))


# ----------------------------------------------------------------------------- data
def open_dataset(data: Any, split: str):
    """A torch Dataset from a dataset folder (``spa_lite.data.load_dataset``) or a Dataset object."""
    if data is None:
        raise ValueError("data=None: pass a dataset folder (spa_lite.data.build_dataset returns one)")
    if isinstance(data, torch.utils.data.Dataset):
        return data, f"<{type(data).__name__} len={len(data)}>"
    path = Path(data)
    if not path.is_dir():
        raise ValueError(f"data={str(data)!r} is not a dataset folder (no such directory); "
                         f"build one with spa_lite.data.build_dataset")
    try:
        from spa_lite.data import load_dataset
    except ImportError as e:
        raise ValueError(f"data={str(data)!r}: the data package (spa_lite.data.load_dataset) is missing: {e}") from e
    try:
        ds = load_dataset(path, split=None if split == "all" else split)
    except (ValueError, FileNotFoundError, KeyError, OSError) as e:
        raise ValueError(f"data={str(data)!r} is not a dataset folder readable by spa_lite.data.load_dataset: {e}") from e
    if len(ds) == 0:
        raise ValueError(f"data={str(data)!r} split={split!r} has no samples")
    return ds, str(path.resolve())


def check_image_size(img_size: int, size: int | None, data_desc: str = "data") -> None:
    """The encoder's ``img_size`` must be the dataset's image side ``size`` (a dataset folder's manifest, a
    Dataset's ``size`` attribute; None: unknown, not checked): the run would otherwise train on the data's
    size and record another, which downstream code (the embodied renders, the probe) then uses."""
    if isinstance(size, int) and not isinstance(size, bool) and size != img_size:
        raise ValueError(f"img_size={img_size} does not match the dataset's image size {size} px "
                         f"(data={data_desc!r}); allowed: img_size={size} (--img-size {size}), or a dataset "
                         f"built with --size {img_size}")


# ----------------------------------------------------------------------------- run
IF_CHANGED = ("raise", "restart")


def run(method: str = "spa", preset: str = "tiny", data: Any = None, out: str | Path | None = None,
        steps: int | None = None, stop_after: int | None = None, progress: bool = True,
        if_changed: str = "raise", **overrides: Any) -> Path:
    """Pre-train (or resume) and return the run folder. ``overrides`` are config fields by name.

    ``if_changed``: what to do when ``out`` holds a checkpoint of another config (e.g. after a code
    change added a field): ``"raise"`` (default), or ``"restart"`` — move the old folder aside to
    ``<out>.stale-<n>`` and start afresh (single process only).
    """
    from spa_lite.train.loop import train  # late: keeps `--help` fast

    check_choice("if_changed", if_changed, IF_CHANGED)
    if steps is not None:
        overrides["steps"] = steps
    if stop_after is not None:
        check_range("stop_after", stop_after, 1, integer=True)
    cfgs = resolve_configs(method, preset, **overrides)
    tcfg: TrainConfig = cfgs["train"]
    out = Path(out) if out is not None else Path("runs") / f"{method}_{preset}_seed{tcfg.seed}"
    if method == "random":
        return _write_random(cfgs, preset, out)
    dataset, data_desc = open_dataset(data, tcfg.split)
    check_image_size(cfgs["encoder"].img_size, getattr(dataset, "size", None), data_desc)
    mcfg = cfgs["model"]
    if method == "spa" and mcfg.bounds_mode == "cameras" and mcfg.depth_stats is None:
        from spa_lite.model.volume import depth_statistics

        # leak-free box: per-family near / far / mean depth of the split trained on, saved in config.json
        cfgs["model"] = dataclasses.replace(mcfg, depth_stats=depth_statistics(dataset, mcfg.bounds_percentile))
    run_config = {"method": method, "preset": preset, "data": data_desc, "encoder": _asdict(cfgs["encoder"]),
                  "model": _asdict(cfgs["model"]), "train": _asdict(tcfg)}
    if tcfg.init_from is not None:
        from spa_lite.model.encoder import load_encoder
        from spa_lite.probe.features import encoder_fingerprint

        run_config["init_from_sha256"] = encoder_fingerprint(load_encoder(tcfg.init_from))
    model = build_model(method, cfgs)
    from spa_lite.train.ddp import process_rank

    if if_changed == "restart":
        _move_stale(out, run_config)
    if process_rank() == 0:  # only rank 0 writes
        atomic_write_json(out / "config.json", run_config)
        atomic_write_json(out / "environment.json", environment_info())
    train(model, dataset, tcfg, out, run_config=run_config, method=method, stop_after=stop_after, progress=progress)
    return out


def _move_stale(out: Path, run_config: dict) -> None:
    """Rename ``out`` to ``<out>.stale-<n>`` when its checkpoint was made with another config."""
    from spa_lite.train.checkpoint import checkpoint_path, load_checkpoint
    from spa_lite.train.ddp import process_rank
    from spa_lite.train.loop import config_differences

    ck = checkpoint_path(out)
    if not ck.is_file():
        return
    try:
        diff = config_differences(load_checkpoint(ck)["config"], run_config)
    except ValueError:
        diff = ["<unreadable checkpoint>"]
    if not diff:
        return
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 or process_rank() != 0:
        raise ValueError(f"if_changed='restart' is for single-process runs; out={str(out)!r} differs in {diff}")
    n = 0
    while out.with_name(f"{out.name}.stale-{n}").exists():
        n += 1
    stale = out.with_name(f"{out.name}.stale-{n}")
    out.rename(stale)
    print(f"out={str(out)!r} held a run with another config (keys {diff}); moved it to {stale}", file=sys.stderr)


def _write_random(cfgs: dict[str, Any], preset: str, out: Path) -> Path:
    """A run folder whose checkpoint holds the seeded, untrained encoder (the 'random' baseline)."""
    from spa_lite.train.checkpoint import save_checkpoint
    from spa_lite.train.loop import write_metrics

    enc = freeze(build_model("random", cfgs))
    run_config = {"method": "random", "preset": preset, "data": None, "encoder": _asdict(cfgs["encoder"]),
                  "model": None, "train": _asdict(cfgs["train"])}
    atomic_write_json(out / "config.json", run_config)
    atomic_write_json(out / "environment.json", environment_info())
    holder = torch.nn.Module()
    holder.encoder = enc
    save_checkpoint(out / "checkpoint.pt", model=holder, ema=None, optimizer=None, scheduler=None, step=0,
                    config=run_config, method="random", rng=[], metrics=[])
    write_metrics(out, [])
    return out


# ----------------------------------------------------------------------------- CLI
def _field_comments(cls: type) -> dict[str, str]:
    """The one-line ``# comment`` after each field in the dataclass source (for --help)."""
    try:
        src = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    return {m.group(1): m.group(2).strip() for m in re.finditer(r"^\s+(\w+)\s*:[^#\n]*#\s*(.*)$", src, re.M)}


def _parse_optional(inner):
    def parse(s: str):
        return None if s.lower() in ("none", "null") else inner(s)
    parse.__name__ = getattr(inner, "__name__", "value")
    return parse


def _add_field(parser: argparse._ArgumentGroup, name: str, tp: Any, help_: str, seen: set[str]) -> None:
    flag = "--" + name.replace("_", "-")
    if name in seen:
        return
    seen.add(name)
    optional = False
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        optional = len(args) < len(get_args(tp))
        tp = args[0] if len(args) == 1 else str
        origin = get_origin(tp)
    kw: dict[str, Any] = {"dest": name, "default": argparse.SUPPRESS, "help": help_}
    if tp is bool:
        parser.add_argument(flag, action=argparse.BooleanOptionalAction, **kw)
        return
    if origin is Literal:
        choices = list(get_args(tp))
        kw["type"] = type(choices[0])
        kw["choices"] = choices + ([None] if optional else [])
        if optional:
            kw["type"] = _parse_optional(type(choices[0]))
    elif origin in (tuple, list):
        elem = [a for a in get_args(tp) if a is not Ellipsis]
        kw["type"] = elem[0] if elem else str
        kw["nargs"] = "+"
    elif tp in (int, float, str):
        kw["type"] = _parse_optional(tp) if optional else tp
    else:
        kw["type"] = json.loads
    if optional:
        kw["help"] = f"{help_} ('none' for None)"
    parser.add_argument(flag, **kw)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m spa_lite.pretrain", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--method", default="spa", choices=METHODS, help="pre-training objective (default spa)")
    ap.add_argument("--preset", default="tiny", choices=PRESETS, help="encoder/model/train preset (default tiny)")
    ap.add_argument("--data", default=None, help="dataset folder (spa_lite.data.build_dataset); not for random")
    ap.add_argument("--out", default=None, help="run folder (default runs/<method>_<preset>_seed<seed>)")
    ap.add_argument("--stop-after", type=int, default=None,
                    help="stop this invocation after N steps (checkpointed); rerun to resume")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("--if-changed", default="raise", choices=IF_CHANGED,
                    help="when --out holds a run of another config: raise (default) or restart (old folder "
                         "moved to <out>.stale-<n>)")
    seen: set[str] = set(_FIXED)
    sections = [("encoder", EncoderConfig), ("mae", MAEConfig), ("spa", spa.SPAConfig), ("train", TrainConfig)]
    for title, cls in sections:
        group = ap.add_argument_group(f"{title} config ({cls.__name__})")
        hints = typing.get_type_hints(cls)
        comments = _field_comments(cls)
        for f in dataclasses.fields(cls):
            _add_field(group, f.name, hints[f.name], comments.get(f.name, ""), seen)
    return ap


def main(argv: list[str] | None = None) -> int:
    from spa_lite.train.loop import NonFiniteLossError

    args = vars(build_parser().parse_args(argv))
    fixed = {k: args.pop(k) for k in _FIXED}
    quiet = args.pop("quiet")
    if_changed = args.pop("if_changed")
    overrides = {k: tuple(v) if isinstance(v, list) else v for k, v in args.items()}
    try:
        out = run(method=fixed["method"], preset=fixed["preset"], data=fixed["data"], out=fixed["out"],
                  stop_after=fixed["stop_after"], progress=not quiet, if_changed=if_changed, **overrides)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except NonFiniteLossError as e:
        print(f"stopped: {e}", file=sys.stderr)
        return 1
    from spa_lite.train.ddp import process_rank

    if process_rank() == 0:
        print(out)
    return 0


__all__ = ["run", "resolve_configs", "applicable", "build_model", "init_encoder", "config_classes", "open_dataset",
           "check_image_size", "build_parser", "main",
           "METHODS", "PRESETS"]

if __name__ == "__main__":
    sys.exit(main())
