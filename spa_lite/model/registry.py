"""The encoder registry: every encoder spec is parsed here, once (issue 27).

A spec is ``[FAMILY:]BODY[@READOUT]``. The family names what the body is and how it loads; the readout
suffix (:mod:`spa_lite.model.readout`) says which vector a policy or probe reads (``cls`` by default).

=============================  ==================================================================
spec                           what it loads
=============================  ==================================================================
``runs/spa_tiny`` / ``x.pt``   an spa-lite run folder or checkpoint (the kit's ViT, EMA weights)
``random:<preset>[:<seed>]``   the kit's ViT at a preset, randomly initialised (seed 0)
``zoo:<name>``                 a shipped release (``data/encoders``; sha256 checked, :mod:`spa_lite.zoo`)
``timm:<model>[@<file>]``      any timm model: random init offline, or the file's weights
``spa:<file>``                 an official SPA release (spa-b / spa-l, .safetensors or .ckpt)
``mae:<file>``                 an official MAE checkpoint (``{'model': ...}``)
``vc1:<file>``                 VC-1 (eai-vc) ViT-B / ViT-L
``dinov2:<file>``              DINOv2 hub weights (with or without registers)
``clip:<file>``                OpenAI CLIP or OpenCLIP (timm trunk) image tower
``r3m:<file>``                 R3M (ResNet-18 / 34 / 50)
``resnet50:<file>``            a torchvision / timm ResNet-50
``decoded:<sup run>``          a state positive control's decoded state (:mod:`spa_lite.model.decoded`)
``control:<kind>``             not an encoder: a probe / policy control (:mod:`spa_lite.probe.controls`)
=============================  ==================================================================

Each family states its preprocessing contract (input size, mean / std, the resize and crop of its own
pipeline), its patch size and feature width (read from the weights) and the readouts it supports
(every family: ``cls``, ``mean``, ``grid:K``). :func:`load` returns a frozen encoder with the kit's
interface (``forward_features`` → ``cls``, ``patch_tokens``; ``config.img_size`` / ``patch_size``), so every
instrument takes every spec. Files are read with ``weights_only=True`` or safetensors; a file that would
run code is refused. :func:`method_name` is the name a result carries.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import torch.nn as nn

from spa_lite.model import encoder as E
from spa_lite.model import external
from spa_lite.model.readout import DEFAULT_READOUT, split_spec


@dataclass(frozen=True)
class Family:
    prefix: str  # "timm" (the spec's "timm:"), "" for a path
    syntax: str
    summary: str
    contract: str  # the preprocessing the family's own pipeline applies
    load: Callable[[str, str], nn.Module] = field(repr=False)  # (body, param) -> frozen encoder
    takes_file: bool = True  # the body is (or ends in) a file path
    kit: bool = False  # the kit's own ViT (pre-training's init_from, the zoo, readout_map)
    readouts: tuple[str, ...] = ("cls", "mean", "grid:K")


@dataclass(frozen=True)
class Spec:
    text: str  # as given
    family: Family
    body: str  # after "family:", before "@readout"
    readout: str

    @property
    def base(self) -> str:
        """The spec without its readout suffix."""
        return f"{self.family.prefix}:{self.body}" if self.family.prefix else self.body

    @property
    def file(self) -> str | None:
        if not self.family.takes_file:
            return None
        if self.family.prefix == "timm":
            return self.body.partition("@")[2] or None
        return self.body


def _run(body: str, param: str, map_location: str = "cpu") -> nn.Module:
    p = Path(body)
    if not (p.is_file() or (p / E.CHECKPOINT_NAME).is_file()):
        raise ValueError(f"{param} path={body!r} is neither a run folder with {E.CHECKPOINT_NAME}, a checkpoint "
                         f"file, nor a spec of a family; allowed: {allowed()}")
    return E.load_checkpoint_encoder(body, map_location=map_location, param=param)


def _random(body: str, param: str) -> nn.Module:
    return E.random_encoder(body, param=param)


def _zoo(body: str, param: str, map_location: str = "cpu") -> nn.Module:
    from spa_lite.zoo_catalog import zoo_path

    return E.load_checkpoint_encoder(zoo_path(body), map_location=map_location, param=param)


def _decoded(body: str, param: str) -> nn.Module:
    from spa_lite.model.decoded import load_decoded

    return load_decoded(body, param)


VIT = "ImageNet mean/std, 224 px, bicubic resize"
FAMILIES: dict[str, Family] = {f.prefix: f for f in (
    Family("", "<run folder> | <checkpoint.pt>", "an spa-lite run folder or checkpoint (EMA encoder)",
           "ImageNet mean/std inside the encoder, its img_size (any multiple of the patch)", _run, kit=True),
    Family("random", "random:<preset>[:<seed>]", "the kit's ViT at a preset, random init (seed 0)",
           "as the kit's ViT", _random, takes_file=False, kit=True),
    Family("zoo", "zoo:<name>", "a shipped release in data/encoders (sha256 checked)", "as the kit's ViT",
           _zoo, takes_file=False, kit=True),
    Family("timm", "timm:<model_name>[@<weights file>]", "any timm model; random init without a file (offline)",
           "the model's pretrained_cfg (input size, mean/std, interpolation)", external.load_timm),
    Family("spa", "spa:<file>", external.LAYOUTS["spa"], VIT + " (SPA's image_transform)", external.load_spa),
    Family("mae", "mae:<file>", external.LAYOUTS["mae"], VIT, external.load_mae),
    Family("vc1", "vc1:<file>", external.LAYOUTS["vc1"], VIT + ", center crop 224 of 256 (eai-vc)", external.load_vc1),
    Family("dinov2", "dinov2:<file>", external.LAYOUTS["dinov2"], "ImageNet mean/std, 224 px (patch 14), bicubic",
           external.load_dinov2),
    Family("clip", "clip:<file>", external.LAYOUTS["clip"], "CLIP mean/std, 224 px, bicubic, center crop",
           external.load_clip),
    Family("r3m", "r3m:<file>", external.LAYOUTS["r3m"], "ImageNet mean/std, 224 px, bilinear, crop 224 of 256",
           external.load_r3m),
    Family("resnet50", "resnet50:<file>", external.LAYOUTS["resnet50"], "ImageNet mean/std, 224 px, bilinear",
           external.load_resnet50),
    Family("decoded", "decoded:<sup run folder>", "a state positive control's decoded state (its head on [CLS]) as the "
           "feature: a diagnostic of the policy, not an encoder", "as the kit's ViT", _decoded),
)}
CONTROL_PREFIX = "control"  # probe / policy controls: named specs, not encoders
NAMED_PREFIXES = tuple(f"{p}:" for p in (*[p for p in FAMILIES if p], CONTROL_PREFIX))


def allowed() -> str:
    return "; ".join(f.syntax for f in FAMILIES.values())


def parse(spec: str | Path) -> Spec:
    """The family, body and readout of ``spec``; an unknown ``family:`` or an empty body is refused."""
    text = str(spec)
    if not text:
        raise ValueError(f"encoder={text!r} is empty; allowed: {allowed()}")
    base, readout = split_spec(text)
    head, sep, body = base.partition(":")
    if sep and head in FAMILIES and head:
        fam = FAMILIES[head]
    elif sep and head == CONTROL_PREFIX:
        raise ValueError(f"encoder={text!r} is a control, not an encoder; the probe and the embodied evaluation "
                         f"take controls as they are (spa_lite.probe.controls, spa_lite.embodied.controls)")
    elif sep and len(head) > 1 and "/" not in head and "." not in head and not Path(base).exists():
        raise ValueError(f"encoder={text!r}: family {head!r} is not one; allowed: {allowed()}")
    else:
        fam, body = FAMILIES[""], base
    if fam.prefix and not body.partition("@")[0]:
        raise ValueError(f"encoder={text!r} names no {fam.prefix} body; allowed: {fam.syntax}")
    return Spec(text, fam, body, readout)


def is_named(spec: str | Path) -> bool:
    """A spec that starts with a family or ``control:`` (its file part, if any, is resolved separately)."""
    return str(spec).startswith(NAMED_PREFIXES)


def resolve_files(spec: str | Path, resolve: Callable[[str], str]) -> str:
    """``spec`` with its file part passed through ``resolve`` (e.g. made absolute under the repository)."""
    s = str(spec)
    if s.startswith(f"{CONTROL_PREFIX}:"):
        return s
    p = parse(s)
    suffix = "" if p.readout == DEFAULT_READOUT or "@" not in s else s[len(p.base):]
    if not p.family.takes_file:
        return s
    if not p.family.prefix:
        return resolve(p.body) + suffix
    if p.family.prefix == "timm":
        name, _, file = p.body.partition("@")
        return f"timm:{name}" + (f"@{resolve(file)}" if file else "") + suffix
    return f"{p.family.prefix}:{resolve(p.body)}" + suffix


def encoder_spec(spec: str | Path) -> str:
    """An encoder argument for the notebooks' tools: named specs as they are, with their file part (and a
    bare path: a run folder or checkpoint) resolved under the repository root."""
    from spa_lite.utils.paths import repo_path

    return resolve_files(spec, lambda f: str(repo_path(f)))


def load_encoder(spec: str | Path, map_location: str = "cpu", param: str = "encoder") -> nn.Module:
    """The frozen encoder of ``spec``, any family (its readout suffix, if any, is refused here: a tool
    applies it). ``param`` names the parameter in errors (``encoder``, ``init_from``); ``map_location``
    applies to the kit's own checkpoints (the others load on the CPU; move the module after)."""
    p = parse(spec)
    if p.readout != DEFAULT_READOUT:
        raise ValueError(f"encoder={p.text!r} names readout {p.readout!r}: load_encoder returns the whole encoder; "
                         f"allowed: {p.base!r} here, with the readout given to the tool (the probe's --readout, or "
                         f"the embodied evaluation, which takes ENCODER@READOUT)")
    if p.family.prefix in ("", "zoo"):
        return p.family.load(p.body, param, map_location)
    return p.family.load(p.body, param)



def native_image_size(module: nn.Module) -> int | None:
    """The input side a tool should feed ``module`` when not told: an external family's contract size (224
    for the released ViTs), None for the kit's ViT (it runs at the data's size, its own img_size)."""
    return int(module.config.img_size) if isinstance(module, external.ExternalEncoder) else None


def method_name(spec: str | Path) -> str:
    """The name a result of ``spec`` carries: ``random:tiny`` → ``random-tiny``, ``zoo:x`` → ``zoo-x``,
    ``runs/spa_tiny`` → ``spa_tiny``, ``timm:vit_small_patch16_224`` → ``timm-vit_small_patch16_224``,
    ``spa:ckpt/spa-b.safetensors`` → ``spa-spa-b``; a readout suffix stays: ``…@grid2``."""
    s = str(spec)
    if s.startswith(f"{CONTROL_PREFIX}:"):
        base, readout = split_spec(s)
        name = "control-" + base[len(CONTROL_PREFIX) + 1:].replace(":", "-")
        return name if readout == DEFAULT_READOUT else f"{name}@{readout.replace(':', '')}"
    p = parse(s)
    if p.readout != DEFAULT_READOUT:
        return f"{method_name(p.base)}@{p.readout.replace(':', '')}"
    f = p.family.prefix
    if f == "random":
        return "random-" + "-".join(x for x in p.body.split(":") if x) if p.body else "random-tiny"
    if f == "zoo":
        return "zoo-" + p.body
    if f == "timm":
        name, _, file = p.body.partition("@")
        return f"timm-{name}" + (f"-{Path(file).stem}" if file else "")
    if f:
        return f"{f}-{Path(p.body).stem}"
    path = Path(p.body)
    if path.suffix == ".pt":
        path = path.parent
    # a generic run folder name ("run", as 01_pretrain writes) takes its parent's name
    return f"{path.parent.name}" if path.name in ("run", "runs", "") and path.parent.name else path.name


def display_name(spec: str | Path) -> str:
    """A short label for tables and figures: a named spec as it is, a path by its run folder's name."""
    s = str(spec)
    if is_named(s) or "/" not in s:
        return s
    return method_name(s)


def describe() -> list[dict]:
    """The families as rows (for docs and ``--help``)."""
    return [{"syntax": f.syntax, "loads": f.summary, "preprocessing": f.contract, "readouts": ", ".join(f.readouts)}
            for f in FAMILIES.values()]


__all__ = ["Family", "Spec", "FAMILIES", "parse", "load_encoder", "method_name", "display_name", "is_named",
           "resolve_files", "encoder_spec", "native_image_size", "allowed", "describe", "NAMED_PREFIXES"]
