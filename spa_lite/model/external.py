"""Encoders from outside the kit: timm models and the released checkpoints of the paper's comparison
(SPA, MAE, DINOv2, VC-1, CLIP, R3M, ResNet-50), behind the kit's encoder interface.

Every instrument asks an encoder for the same thing (:mod:`spa_lite.model.encoder`): images as float RGB
in [0, 1] → ``forward_features`` → ``{"cls": [B, D], "patch_tokens": [B, N, D]}``, plus ``config.img_size``,
``config.patch_size`` and ``embed_dim``. :class:`ExternalEncoder` gives a timm model that interface: it
normalises with the family's mean / std, reads timm's tokens (after the final norm) and names the
prefix tokens it drops (registers). A ViT runs at any multiple of its patch (timm's ``dynamic_img_size``:
the position embedding resampled bicubically); a CNN's "patches" are its last feature map (stride 32)
and its [CLS] is the global average pool (R3M's embedding).

Each family reads its official layout (:data:`LAYOUTS`), infers the width, depth, patch and grid from
the weights (so a ViT-S, -B or -L checkpoint, or a test's tiny one with the real key names, needs no
flag; heads = width / 64 as in every released ViT of these families), builds the timm model of that
shape, converts with timm's own ``checkpoint_filter_fn`` (OpenAI CLIP, DINOv2) and loads it strictly:
missing or unexpected keys are listed in the error. Files are read with ``weights_only=True`` or
safetensors (:func:`read_weights`); nothing in them runs.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import torch
import torch.nn as nn

from spa_lite.model.encoder import IMAGENET_MEAN, IMAGENET_STD, PatchGrid, freeze

CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)


@dataclass(frozen=True)
class Contract:
    """A family's preprocessing: what its own pipeline feeds the network."""

    img_size: int  # input side in px (the kit renders / resizes to it)
    mean: tuple[float, float, float]
    std: tuple[float, float, float]
    interpolation: str  # how the family's pipeline resizes (the kit resizes bilinearly; recorded here)
    crop: str = "none"  # the family's crop (the kit renders square frames at img_size: no crop)

    def as_dict(self) -> dict:
        return {"img_size": self.img_size, "mean": list(self.mean), "std": list(self.std),
                "interpolation": self.interpolation, "crop": self.crop}


@dataclass(frozen=True)
class ExternalConfig:
    """What the instruments read from ``encoder.config`` (ViTEncoder's names) of a feature source that is not
    the kit's ViT (a timm model, an official checkpoint, a decoded state)."""

    img_size: int
    patch_size: int
    embed_dim: int
    in_chans: int = 3
    family: str = "timm"
    model_name: str = ""


class ExternalEncoder(PatchGrid, nn.Module):
    """A timm ViT or CNN behind the kit's encoder interface (frozen, eval)."""

    def __init__(self, model: nn.Module, kind: str, contract: Contract, family: str, model_name: str,
                 patch_size: int, embed_dim: int) -> None:
        super().__init__()
        if kind not in ("vit", "cnn"):
            raise ValueError(f"kind={kind!r} must be 'vit' or 'cnn'")
        self.model, self.kind, self.contract = model, kind, contract
        self.config = ExternalConfig(img_size=contract.img_size, patch_size=patch_size, embed_dim=embed_dim,
                                     family=family, model_name=model_name)
        self.register_buffer("pixel_mean", torch.tensor(contract.mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("pixel_std", torch.tensor(contract.std).view(1, 3, 1, 1), persistent=False)

    def normalize(self, images: torch.Tensor) -> torch.Tensor:
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images must be [B, 3, H, W] in [0, 1], got {tuple(images.shape)}")
        return (images - self.pixel_mean) / self.pixel_std

    def forward_features(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        self.grid_size(images.shape[-2], images.shape[-1])
        x = self.normalize(images)
        if self.kind == "cnn":
            f = self.model.forward_features(x)  # [B, C, h, w]
            patches = f.flatten(2).transpose(1, 2)
            return {"cls": patches.mean(1), "patch_tokens": patches}
        tokens = self.model.forward_features(x)  # [B, prefix + N, D], after the final norm
        pooled = self.model.forward_head(tokens, pre_logits=True)  # the model's own pooling ([CLS] for these)
        return {"cls": pooled, "patch_tokens": tokens[:, self.model.num_prefix_tokens:]}

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.forward_features(images)["cls"]


# ----------------------------------------------------------------------------- reading files
def read_weights(path: str | Path, param: str = "encoder") -> dict[str, Any]:
    """A weights file as a dict: ``.safetensors`` with safetensors, anything else with
    ``torch.load(weights_only=True)`` (:func:`spa_lite.utils.io.safe_torch_load`)."""
    from spa_lite.utils.io import safe_torch_load

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{param}={str(path)!r} is not a file")
    if p.suffix == ".safetensors":
        from safetensors.torch import load_file

        try:
            return dict(load_file(str(p)))
        except Exception as e:
            raise ValueError(f"{param}={str(path)!r} is not a readable safetensors file: {e}") from e
    data = safe_torch_load(p, param)
    if not isinstance(data, dict):
        raise ValueError(f"{param}={str(path)!r} holds a {type(data).__name__}, not a state dict")
    return data


def unwrap(data: dict, keys: tuple[str, ...]) -> dict:
    """The state dict inside the first wrapper key present (``model``, ``state_dict``, ...)."""
    for k in keys:
        if isinstance(data.get(k), dict):
            return data[k]
    return data


def strip_prefix(state: dict, prefix: str, drop: tuple[str, ...] = ()) -> dict:
    """Keys under ``prefix`` with it removed (all keys when none has it), without those naming ``drop``."""
    if prefix and any(k.startswith(prefix) for k in state):
        state = {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}
    return {k: v for k, v in state.items() if not any(d in k for d in drop)}


def _tensors(state: dict, where: str) -> dict[str, torch.Tensor]:
    bad = [k for k, v in state.items() if not isinstance(v, torch.Tensor)]
    if bad or not state:
        raise ValueError(f"{where}: not a state dict of tensors ({'empty' if not state else f'non-tensors at {bad[:4]}'})")
    return {k: v.float() if v.is_floating_point() else v for k, v in state.items()}


# ----------------------------------------------------------------------------- building timm models
def _timm():
    from spa_lite.model.timm_compat import import_timm

    return import_timm()


def _strict_load(model: nn.Module, state: dict, where: str) -> None:
    want = model.state_dict()
    missing = sorted(set(want) - set(state))
    unexpected = sorted(set(state) - set(want))
    if missing or unexpected:
        raise ValueError(f"{where} does not fit {type(model).__name__}: missing keys {missing[:8]}"
                         f"{' …' if len(missing) > 8 else ''}, unexpected keys {unexpected[:8]}"
                         f"{' …' if len(unexpected) > 8 else ''}")
    wrong = [f"{k} {tuple(state[k].shape)} vs {tuple(want[k].shape)}" for k in want
             if tuple(state[k].shape) != tuple(want[k].shape)]
    if wrong:
        raise ValueError(f"{where}: wrong shapes {wrong[:4]}")
    model.load_state_dict(state, strict=True)


def vit_shape(state: dict, where: str) -> dict:
    """Width, depth, heads, MLP ratio, patch and native grid of a timm-layout ViT state dict."""
    if "patch_embed.proj.weight" not in state or "pos_embed" not in state:
        raise ValueError(f"{where}: no 'patch_embed.proj.weight' / 'pos_embed': not a ViT in timm's layout "
                         f"(keys start {sorted(state)[:6]})")
    w = state["patch_embed.proj.weight"]
    d, p = int(w.shape[0]), int(w.shape[-1])
    depth = len({int(m.group(1)) for k in state for m in [re.match(r"blocks\.(\d+)\.", k)] if m})
    if depth == 0:
        raise ValueError(f"{where}: no 'blocks.<i>.' keys: not a ViT in timm's layout")
    fc1 = state.get("blocks.0.mlp.fc1.weight")
    if fc1 is None:
        raise ValueError(f"{where}: no 'blocks.0.mlp.fc1.weight' (a SwiGLU MLP, e.g. DINOv2-g, is not supported)")
    n_pos = int(state["pos_embed"].shape[1])
    prefix = 1 if "cls_token" in state else 0
    grid = int(round((n_pos - prefix) ** 0.5))
    if grid * grid != n_pos - prefix:
        raise ValueError(f"{where}: pos_embed of {n_pos} positions is not [CLS] + a square grid")
    return dict(embed_dim=d, depth=depth, num_heads=max(1, d // 64), mlp_ratio=fc1.shape[0] / d, patch_size=p,
                img_size=grid * p, qkv_bias="blocks.0.attn.qkv.bias" in state)


def build_vit(base: str, shape: dict, **extra):
    """timm model ``base``'s architecture at ``shape`` (any width: a test's tiny one included)."""
    timm = _timm()
    kw = {"pretrained": False, "num_classes": 0, "dynamic_img_size": True, **shape, **extra}
    return timm.create_model(base, **kw)


def vit_encoder(state: dict, base: str, family: str, contract: Contract, where: str, shape: dict | None = None,
                **extra) -> ExternalEncoder:
    """A timm ViT of ``base``'s architecture at ``shape`` (default: read from ``state``, timm layout), its weights
    converted by timm's ``checkpoint_filter_fn`` and loaded strictly; ``extra``: more ``create_model`` arguments."""
    shape = vit_shape(state, where) if shape is None else shape
    model = build_vit(base, shape, **extra)
    from timm.models.vision_transformer import checkpoint_filter_fn

    _strict_load(model, checkpoint_filter_fn(state, model), where)
    return freeze(ExternalEncoder(freeze(model), "vit", _at(contract, shape["patch_size"]), family,
                                  arch_name(base, shape), shape["patch_size"], shape["embed_dim"]))


def arch_name(base: str, shape: dict) -> str:
    """``base`` (the timm architecture) at the checkpoint's shape, e.g. ``vit_base_patch16_224[D384,L12,P16,224px]``."""
    return (f"{base}[D{shape['embed_dim']},L{shape['depth']},P{shape['patch_size']},{shape['img_size']}px]")


def _at(contract: Contract, patch: int) -> Contract:
    """The contract's input side rounded to a multiple of the patch (a tiny test model's patch)."""
    if contract.img_size % patch == 0:
        return contract
    from dataclasses import replace

    return replace(contract, img_size=max(patch, round(contract.img_size / patch) * patch))


# ----------------------------------------------------------------------------- the families
VIT_IMAGENET = Contract(224, IMAGENET_MEAN, IMAGENET_STD, "bicubic")
LAYOUTS: dict[str, str] = {
    "spa": "HaoyiZhu/SPA releases: spa-b / spa-l .safetensors, or a .ckpt whose 'state_dict' keys start with "
           "'model.img_backbone.' (decoder, upsample, readout, mask and head keys dropped); timm ViT, [CLS]",
    "mae": "facebookresearch/mae: {'model': timm ViT state dict} (decoder_* and mask_token dropped)",
    "vc1": "facebookresearch/eai-vc VC-1 (vc1_vitb / vc1_vitl): {'model': timm ViT state dict}, MAE-trained",
    "dinov2": "facebookresearch/dinov2 hub weights (dinov2_vit{s,b,l}14[_reg4]_pretrain.pth): a bare state dict "
              "with mask_token, LayerScale ls1/ls2 and optional register_tokens; converted by timm",
    "clip": "OpenAI CLIP (visual.* keys of the full model, e.g. ViT-B/16) or OpenCLIP with a timm trunk "
            "(visual.trunk.*); QuickGELU for the OpenAI layout; converted by timm; [CLS] before the projection",
    "r3m": "facebookresearch/r3m: {'r3m': {'module.convnet.<torchvision resnet key>': ...}} (resnet18/34/50); "
           "the embedding is the global average pool",
    "resnet50": "a torchvision / timm ResNet-50 state dict (optionally under 'state_dict' or 'model'; fc dropped)",
}


def load_spa(path: str, param: str = "encoder") -> ExternalEncoder:
    data = unwrap(read_weights(path, param), ("state_dict", "model"))
    state = _tensors(strip_prefix(data, "model.img_backbone.", ("decoder", "head", "upsample", "mask", "readout")),
                     f"{param}={path!r} (spa)")
    return vit_encoder(state, "vit_base_patch16_224", "spa", VIT_IMAGENET, f"{param}={path!r} (spa)")


def _load_mae_like(path: str, family: str, param: str, contract: Contract) -> ExternalEncoder:
    data = unwrap(read_weights(path, param), ("model", "state_dict"))
    state = _tensors(strip_prefix(data, "module.", ("decoder", "mask_token", "head.")), f"{param}={path!r} ({family})")
    return vit_encoder(state, "vit_base_patch16_224", family, contract, f"{param}={path!r} ({family})")


def load_mae(path: str, param: str = "encoder") -> ExternalEncoder:
    return _load_mae_like(path, "mae", param, VIT_IMAGENET)


def load_vc1(path: str, param: str = "encoder") -> ExternalEncoder:
    # eai-vc's vit_transforms: Resize(256, bicubic), CenterCrop(224), ImageNet mean / std
    return _load_mae_like(path, "vc1", param, Contract(224, IMAGENET_MEAN, IMAGENET_STD, "bicubic", "center 224 of 256"))


def load_dinov2(path: str, param: str = "encoder") -> ExternalEncoder:
    where = f"{param}={path!r} (dinov2)"
    data = unwrap(read_weights(path, param), ("teacher", "model", "state_dict"))
    state = _tensors(strip_prefix(data, "backbone.", ("dino_head", "ibot_head")), where)
    if "mask_token" not in state:  # timm's converter recognises the official layout by it
        state["mask_token"] = torch.zeros(1, state["cls_token"].shape[-1])
    regs = int(state["register_tokens"].shape[1]) if "register_tokens" in state else 0
    base = "vit_small_patch14_reg4_dinov2" if regs else "vit_small_patch14_dinov2"
    shape = vit_shape({k: v for k, v in state.items() if k != "register_tokens"}, where)
    return vit_encoder(state, base, "dinov2", Contract(224, IMAGENET_MEAN, IMAGENET_STD, "bicubic"), where, shape,
                       **({"reg_tokens": regs} if regs else {}))


def load_clip(path: str, param: str = "encoder") -> ExternalEncoder:
    where = f"{param}={path!r} (clip)"
    data = unwrap(read_weights(path, param), ("state_dict", "model"))
    state = _tensors({k: v for k, v in data.items() if k.startswith(("visual.", "module.visual."))} or data, where)
    contract = Contract(224, CLIP_MEAN, CLIP_STD, "bicubic", "center 224")
    if any(k.endswith("visual.class_embedding") for k in state):  # the OpenAI layout
        pre = "module.visual." if "module.visual.class_embedding" in state else "visual."
        conv = state[pre + "conv1.weight"]
        d, p = int(conv.shape[0]), int(conv.shape[-1])
        depth = len({int(m.group(1)) for k in state for m in [re.match(re.escape(pre) + r"transformer\.resblocks\.(\d+)\.", k)] if m})
        n_pos = int(state[pre + "positional_embedding"].shape[0])
        grid = int(round((n_pos - 1) ** 0.5))
        hidden = int(state[pre + "transformer.resblocks.0.mlp.c_fc.weight"].shape[0])
        out_dim = int(state[pre + "proj"].shape[1]) if pre + "proj" in state else 0
        shape = dict(embed_dim=d, depth=depth, num_heads=max(1, d // 64), mlp_ratio=hidden / d, patch_size=p,
                     img_size=grid * p)
        return vit_encoder(state, "vit_base_patch16_clip_quickgelu_224", "clip", contract, where, shape,
                           **({"num_classes": out_dim} if out_dim else {}))
    # OpenCLIP with a timm trunk: the trunk's own layout
    trunk = strip_prefix(state, "module.visual.trunk." if any(k.startswith("module.visual.trunk.") for k in state)
                         else "visual.trunk.")
    return vit_encoder(trunk, "vit_base_patch16_clip_224", "clip", contract, where)


RESNETS = {(2, 2, 2, 2, False): "resnet18", (3, 4, 6, 3, False): "resnet34", (3, 4, 6, 3, True): "resnet50",
           (3, 4, 23, 3, True): "resnet101"}


def resnet_encoder(state: dict, family: str, where: str, contract: Contract) -> ExternalEncoder:
    blocks = tuple(len({int(m.group(1)) for k in state for m in [re.match(rf"layer{i}\.(\d+)\.", k)] if m})
                   for i in (1, 2, 3, 4))
    name = RESNETS.get((*blocks, "layer1.0.conv3.weight" in state))
    if name is None:
        raise ValueError(f"{where}: blocks per stage {blocks} are no ResNet of {sorted(set(RESNETS.values()))} "
                         f"in torchvision's layout (keys start {sorted(state)[:6]})")
    model = _timm().create_model(name, pretrained=False, num_classes=0)
    _strict_load(model, state, where)
    return freeze(ExternalEncoder(freeze(model), "cnn", contract, family, name, 32, int(model.num_features)))


RESNET_CONTRACT = Contract(224, IMAGENET_MEAN, IMAGENET_STD, "bilinear", "center 224 of 256")


def load_r3m(path: str, param: str = "encoder") -> ExternalEncoder:
    where = f"{param}={path!r} (r3m)"
    data = unwrap(read_weights(path, param), ("r3m", "state_dict", "model"))
    state = _tensors(strip_prefix(data, "module.convnet.", ("fc.",)), where)
    return resnet_encoder(state, "r3m", where, RESNET_CONTRACT)


def load_resnet50(path: str, param: str = "encoder") -> ExternalEncoder:
    where = f"{param}={path!r} (resnet50)"
    data = unwrap(read_weights(path, param), ("state_dict", "model"))
    state = _tensors(strip_prefix(data, "module.", ("fc.",)), where)
    return resnet_encoder(state, "resnet50", where, RESNET_CONTRACT)


def load_timm(body: str, param: str = "encoder") -> ExternalEncoder:
    """``timm:<model_name>[@<weights file>]``: timm's architecture, random init (offline) or the file's
    weights (through the model's ``checkpoint_filter_fn`` where timm has one); the model's own
    pretrained config gives the preprocessing."""
    name, _, file = body.partition("@")
    timm = _timm()
    if not name or not timm.is_model(name):
        close = timm.list_models(f"*{name[:12]}*")[:8] if name else []
        raise ValueError(f"{param}='timm:{body}': {name!r} is not a timm model name; e.g. {close or ['vit_small_patch16_224']}")
    try:  # a ViT at any multiple of its patch
        model = timm.create_model(name, pretrained=False, num_classes=0, dynamic_img_size=True)
    except TypeError:  # a model without that option (a CNN)
        model = timm.create_model(name, pretrained=False, num_classes=0)
    if file:
        where = f"{param}='timm:{body}'"
        state = _tensors(unwrap(read_weights(file, param), ("state_dict", "model")), where)
        module = __import__(type(model).__module__, fromlist=["checkpoint_filter_fn"])
        filt: Callable | None = getattr(module, "checkpoint_filter_fn", None)
        state = filt(state, model) if filt is not None else state
        state = {k: v for k, v in state.items() if not k.startswith(("head.", "fc.", "classifier."))}
        _strict_load(model, state, where)
    cfg = model.pretrained_cfg or {}
    size = int((cfg.get("input_size") or (3, 224, 224))[-1])
    contract = Contract(size, tuple(cfg.get("mean", IMAGENET_MEAN)), tuple(cfg.get("std", IMAGENET_STD)),
                        str(cfg.get("interpolation", "bicubic")), f"{cfg.get('crop_pct', 1.0)} center crop")
    if hasattr(model, "patch_embed"):
        ps = model.patch_embed.patch_size
        patch = int(ps[0] if isinstance(ps, (tuple, list)) else ps)
        return freeze(ExternalEncoder(freeze(model), "vit", _at(contract, patch), "timm", name, patch,
                                      int(model.num_features)))
    reduction = int(model.feature_info[-1]["reduction"]) if getattr(model, "feature_info", None) else 32
    return freeze(ExternalEncoder(freeze(model), "cnn", contract, "timm", name, reduction, int(model.num_features)))


__all__ = ["Contract", "ExternalConfig", "ExternalEncoder", "read_weights", "unwrap", "strip_prefix", "vit_shape",
           "build_vit", "vit_encoder", "resnet_encoder", "LAYOUTS", "load_spa", "load_mae", "load_vc1", "load_dinov2",
           "load_clip", "load_r3m", "load_resnet50", "load_timm", "CLIP_MEAN", "CLIP_STD", "VIT_IMAGENET"]
