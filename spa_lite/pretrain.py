"""Pre-train an encoder: ``python -m spa_lite.pretrain spa-tiny --data DIR --out RUN --train.steps N``.

Methods (Finding 5's comparison, on the same data, encoder, steps and augmentation):

- ``spa``: :class:`spa_lite.model.spa.SPAModel` — volume rendering of colour, depth, semantics;
- ``mae``: :class:`spa_lite.model.mae.MAEModel` — pixel reconstruction of masked patches;
- ``sup``: :class:`spa_lite.model.supervised.SupModel` — the positive controls (depth + normals, or
  scene-frame xyz + camera pose, regressed from ground truth; instrument calibrators, not methods);
- ``random``: no training; the run folder holds the seeded, untrained encoder, so downstream
  code treats it like the others.

The configuration is one tree (:mod:`spa_lite.configs`); the first argument names a preset tree
(``spa-tiny``, ``spa-vit-b``, ``mae-tiny``, ``random-tiny``, …) and every leaf is a flag under its
path, parsed by tyro with its default and comment shown in ``--help``: ``--model.mask-ratio 0.75``,
``--model.loss.no-depth-loss``, ``--train.augment none``, ``--train.layer-decay None``.
``--print-config`` prints the resolved tree and exits. Unknown flags (also the flat names of older
versions, e.g. ``--depth-loss``) and invalid values are refused with the closest flag suggested. The
run folder (``--out``) gets ``checkpoint.pt`` (atomic), ``metrics.csv``, ``config.json`` (the
resolved tree) and ``environment.json``; running the same command again resumes from the
checkpoint. Under ``torchrun --nproc_per_node N`` the same command trains with DistributedDataParallel.

Python API (for notebooks; overrides by dotted path or a leaf's unique bare name)::

    run_dir = spa_lite.pretrain.run(method="mae", preset="tiny", data=DIR, out="runs/mae", steps=500,
                                    mask_ratio=0.75)
    run_dir = spa_lite.pretrain.run("spa", "tiny", data=DIR, out=OUT, **{"model.loss.depth_loss": False})
"""
from __future__ import annotations

import dataclasses
import json
import os
import sys
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import torch

from spa_lite.utils.tyro_cli import parse_cli
from spa_lite.configs import METHODS, PRESETS as CONFIG_PRESETS, SIZES, PretrainConfig, make_config, to_dict
from spa_lite.model.encoder import ViTEncoder, freeze
from spa_lite.model.build import fresh_model
from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_json
from spa_lite.utils.validate import check_choice, check_range

PRESETS = SIZES  # the `preset` argument of run(): the encoder size of the `<method>-<size>` tree


# ----------------------------------------------------------------------------- model
def build_model(cfg: PretrainConfig) -> torch.nn.Module:
    """The method's model at step 0, seeded by ``train.seed``: a freshly initialised encoder, or the
    EMA encoder of ``train.init_from`` (paper App. E.2: SPA starts from MAE weights)."""
    model = fresh_model(cfg)
    if cfg.train.init_from is not None:
        init_encoder(model.encoder if cfg.model else model, cfg.train.init_from)
    return model


def init_encoder(encoder: ViTEncoder, init_from: str) -> str:
    """Load the EMA encoder weights of run folder / checkpoint ``init_from`` into ``encoder`` (in place,
    still trainable); returns the source's weight fingerprint (sha256)."""
    from spa_lite.model.registry import load_encoder
    from spa_lite.probe.features import encoder_fingerprint

    src = load_encoder(init_from, param="init_from")
    if not isinstance(src, ViTEncoder):
        raise ValueError(f"init_from={init_from!r} is a {type(src).__name__}, not the kit's ViT; allowed: an spa-lite "
                         f"run folder or checkpoint, random:<preset>[:<seed>] or zoo:<name> (convert a timm-layout "
                         f"ViT with spa_lite.model.timm_keys.vit_encoder_from_timm)")
    if dataclasses.asdict(src.config) != dataclasses.asdict(encoder.config):
        diff = {k: (v, getattr(encoder.config, k)) for k, v in dataclasses.asdict(src.config).items()
                if getattr(encoder.config, k) != v}
        # drop-path does not change the weights' shapes; anything else must match
        shape_keys = {k for k in diff if k != "drop_path"}
        if shape_keys:
            raise ValueError(f"init_from={init_from!r} holds an encoder with another config "
                             f"({ {k: diff[k] for k in shape_keys} } as (source, this run)); allowed: the same preset")
    encoder.load_state_dict(src.state_dict())
    return encoder_fingerprint(src)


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
    """Pre-train (or resume) preset tree ``<method>-<preset>`` with ``overrides`` (dotted paths such as
    ``"model.loss.depth_loss"`` or a leaf's unique bare name such as ``depth_loss``) and return the run
    folder. See :func:`run_config` for the rest."""
    if steps is not None:
        overrides["train.steps"] = steps
    cfg = make_config(method, preset, overrides)
    return run_config(cfg, data=data, out=out, stop_after=stop_after, progress=progress, if_changed=if_changed,
                      preset=preset)


def run_config(cfg: PretrainConfig, data: Any = None, out: str | Path | None = None, stop_after: int | None = None,
               progress: bool = True, if_changed: str = "raise", preset: str | None = None) -> Path:
    """Pre-train (or resume) the config tree ``cfg`` on ``data`` into run folder ``out``.

    ``if_changed``: what to do when ``out`` holds a checkpoint of another config (e.g. after a code
    change added a field): ``"raise"`` (default), or ``"restart"`` — move the old folder aside to
    ``<out>.stale-<n>`` and start afresh (single process only). ``preset`` is recorded in
    ``config.json`` (the encoder size the tree came from).
    """
    from spa_lite.train.loop import train  # late: keeps `--help` fast

    check_choice("if_changed", if_changed, IF_CHANGED)
    if stop_after is not None:
        check_range("stop_after", stop_after, 1, integer=True)
    method = cfg.method
    out = Path(out) if out is not None else Path("runs") / f"{method}_{preset or 'custom'}_seed{cfg.train.seed}"
    if method == "random":
        return _write_random(cfg, preset, out)
    dataset, data_desc = open_dataset(data, cfg.train.split)
    check_image_size(cfg.encoder.img_size, getattr(dataset, "size", None), data_desc)
    if method == "spa" and cfg.model.bounds_mode == "cameras" and cfg.model.depth_stats is None:
        from spa_lite.model.volume import depth_statistics

        # leak-free box: per-family near / far / mean depth of the split trained on, saved in config.json
        cfg = dataclasses.replace(cfg, model=dataclasses.replace(
            cfg.model, depth_stats=depth_statistics(dataset, cfg.model.bounds_percentile)))
    tree = to_dict(cfg)
    run_cfg = {"method": method, "preset": preset, "data": data_desc,
               **{k: tree[k] for k in ("encoder", "model", "train")}}
    if cfg.train.init_from is not None:
        from spa_lite.model.registry import load_encoder
        from spa_lite.probe.features import encoder_fingerprint

        run_cfg["init_from_sha256"] = encoder_fingerprint(load_encoder(cfg.train.init_from, param="init_from"))
    model = build_model(cfg)
    from spa_lite.train.ddp import process_rank

    if if_changed == "restart":
        _move_stale(out, run_cfg)
    if process_rank() == 0:  # only rank 0 writes
        atomic_write_json(out / "config.json", run_cfg)
        atomic_write_json(out / "environment.json", environment_info())
    train(model, dataset, cfg.train, out, run_config=run_cfg, method=method, stop_after=stop_after,
          progress=progress)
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


def _write_random(cfg: PretrainConfig, preset: str | None, out: Path) -> Path:
    """A run folder whose checkpoint holds the seeded, untrained encoder (the 'random' baseline)."""
    from spa_lite.train.checkpoint import save_checkpoint
    from spa_lite.train.loop import write_metrics

    enc = freeze(build_model(cfg))
    tree = to_dict(cfg)
    run_config = {"method": "random", "preset": preset, "data": None, "encoder": tree["encoder"],
                  "model": None, "train": tree["train"]}
    atomic_write_json(out / "config.json", run_config)
    atomic_write_json(out / "environment.json", environment_info())
    holder = torch.nn.Module()
    holder.encoder = enc
    save_checkpoint(out / "checkpoint.pt", model=holder, ema=None, optimizer=None, scheduler=None, step=0,
                    config=run_config, method="random", rng=[], metrics=[])
    write_metrics(out, [])
    return out


# ----------------------------------------------------------------------------- CLI
def _flat_flag_hint(argv: list[str]) -> str | None:
    """The flags of the flat CLI of older versions (``--method``, ``--preset``, ``--steps``, …) → a line
    naming what replaces them, or None."""
    if any(a in ("--method", "--preset") or a.startswith(("--method=", "--preset=")) for a in argv):
        return ("--method / --preset are gone: name the preset tree first, e.g. `python -m spa_lite.pretrain "
                f"spa-tiny --data DIR ...`; trees: {sorted(CONFIG_PRESETS)}")
    return None




def main(argv: list[str] | None = None) -> int:
    import tyro

    from spa_lite.configs import PRESET_DESCRIPTIONS
    from spa_lite.train.loop import NonFiniteLossError

    argv = list(sys.argv[1:] if argv is None else argv)
    hint = _flat_flag_hint(argv)
    if hint:
        print(f"error: {hint}", file=sys.stderr)
        return 2
    tree_type = Union[tuple(Annotated[PretrainConfig, tyro.conf.subcommand(
        name=name, default=cfg, description=PRESET_DESCRIPTIONS[name], prefix_name=False)]
        for name, cfg in CONFIG_PRESETS.items())]

    def command(config, data=None, out=None, stop_after=None, quiet=False, if_changed="raise", print_config=False):
        """Pre-train an encoder (spa_lite.pretrain): name a preset tree, then override its leaves by path."""
        return config, data, out, stop_after, quiet, if_changed, print_config

    command.__annotations__ = {
        "config": Annotated[tree_type, tyro.conf.arg(name="")],
        "data": Annotated[str | None, tyro.conf.arg(help="dataset folder (spa_lite.data.build_dataset); not for random")],
        "out": Annotated[str | None, tyro.conf.arg(help="run folder (default runs/<method>_<size>_seed<seed>)")],
        "stop_after": Annotated[int | None, tyro.conf.arg(help="stop this invocation after N steps (checkpointed); rerun to resume")],
        "quiet": Annotated[bool, tyro.conf.arg(help="no progress bar")],
        "if_changed": Annotated[Literal[IF_CHANGED], tyro.conf.arg(
            help="when --out holds a run of another config: raise, or restart (old folder moved to <out>.stale-<n>)")],
        "print_config": Annotated[bool, tyro.conf.arg(help="print the resolved config tree as JSON and exit")],
    }
    parsed, code = parse_cli(command, argv, prog="python -m spa_lite.pretrain",
                             config=(tyro.conf.AvoidSubcommands, tyro.conf.CascadeSubcommandArgs))
    if parsed is None:  # a usage error (tyro's boxed message, as one line) or --help
        return code
    cfg, data, out, stop_after, quiet, if_changed, print_config = parsed
    if print_config:
        print(json.dumps(to_dict(cfg), indent=2))
        return 0
    size = next((a.split("-", 1)[1] for a in argv if a in CONFIG_PRESETS), None)  # the tree named
    try:
        from spa_lite.utils.validate import check_out_dir

        check_out_dir("out", out)
        out = run_config(cfg, data=data, out=out, stop_after=stop_after, progress=not quiet, if_changed=if_changed,
                         preset=size)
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


__all__ = ["run", "run_config", "build_model", "init_encoder", "open_dataset", "check_image_size", "main",
           "METHODS", "PRESETS"]

if __name__ == "__main__":
    sys.exit(main())
