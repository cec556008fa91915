"""The kit's ViT (:class:`spa_lite.model.encoder.ViTEncoder`) and timm's ``VisionTransformer``: one exact
key map, both ways.

The kit keeps its own module for pre-training (MAE masking with a mask token refilled after the
encoder, fixed 2-D sin-cos positions recomputed exactly at any grid): timm imports here only with a
stand-in for torchvision (:mod:`spa_lite.model.timm_compat`), which the kit's core should not depend on.
Speed is not the reason: ``benchmarks/bench_timm_vit.py`` measured both within 3 % on this CPU (tiny 64 px
and ViT-B 224 px, frozen forward and training step). The two are the same network: pre-norm blocks,
LayerNorm eps 1e-6, qkv with bias, exact GELU, [CLS] after the final norm. So a state dict maps one-to-one:

==========================  ==============================
ViTEncoder                  timm VisionTransformer
==========================  ==============================
patch_embed.{weight,bias}   patch_embed.proj.{weight,bias}
cls_token                   cls_token
(sin-cos, computed)         pos_embed [1, 1 + N, D] (a zero row for [CLS])
blocks.i.mlp.0 / mlp.2      blocks.i.mlp.fc1 / mlp.fc2
mask_token                  (none: dropped; zeros when mapped back)
everything else             the same name
==========================  ==============================

:func:`timm_vit` builds the timm model of a ViTEncoder with its weights; its ``forward_features`` on
normalised images equals the encoder's at ``img_size`` (``tests/test_encoder_registry.py``).
:func:`from_timm_state_dict` maps back and refuses a ``pos_embed`` that is not the sin-cos one (a learned
position embedding is a timm model: load it with the ``timm:`` / ``mae:`` families instead).
"""
from __future__ import annotations

import dataclasses

import torch

from spa_lite.model.encoder import EncoderConfig, ViTEncoder, freeze
from spa_lite.model.pos_embed import sincos_2d

# ViTEncoder's name part → timm's (the table above); every other name is the same on both sides
_RENAMES = (("patch_embed.", "patch_embed.proj."), ("mlp.0.", "mlp.fc1."), ("mlp.2.", "mlp.fc2."))


def _rename(key: str, to_timm: bool) -> str:
    for ours, theirs in _RENAMES:
        src, dst = (ours, theirs) if to_timm else (theirs, ours)
        if src in key:
            return key.replace(src, dst, 1)
    return key


def sincos_pos_embed(cfg: EncoderConfig) -> torch.Tensor:
    """The position embedding ViTEncoder adds at ``img_size``, in timm's layout [1, 1 + N, D]."""
    g = cfg.img_size // cfg.patch_size
    return torch.cat([torch.zeros(1, cfg.embed_dim), sincos_2d(cfg.embed_dim, g, g)])[None]


def to_timm_state_dict(encoder: ViTEncoder) -> dict[str, torch.Tensor]:
    out = {_rename(k, to_timm=True): v.detach().clone() for k, v in encoder.state_dict().items() if k != "mask_token"}
    out["pos_embed"] = sincos_pos_embed(encoder.config).to(encoder.cls_token.dtype)
    return out


def from_timm_state_dict(state: dict[str, torch.Tensor], cfg: EncoderConfig, atol: float = 1e-5) -> dict:
    """A ViTEncoder state dict from a timm one (what :func:`to_timm_state_dict` wrote)."""
    if "pos_embed" not in state:
        raise ValueError("state dict has no 'pos_embed': not a timm VisionTransformer with [CLS]")
    want = sincos_pos_embed(cfg)
    got = state["pos_embed"].float()
    if got.shape != want.shape or not torch.allclose(got, want, atol=atol):
        raise ValueError(f"pos_embed {tuple(got.shape)} is not the fixed sin-cos embedding of img_size={cfg.img_size}, "
                         f"patch_size={cfg.patch_size}; a learned one is a timm model (load it as timm:/mae:/spa:)")
    out = {_rename(k, to_timm=False): v for k, v in state.items() if k != "pos_embed"}
    out.setdefault("mask_token", torch.zeros(1, 1, cfg.embed_dim, dtype=state["cls_token"].dtype))
    return out


def timm_kwargs(cfg: EncoderConfig) -> dict:
    """``timm.models.vision_transformer.VisionTransformer`` arguments of the same network."""
    return dict(img_size=cfg.img_size, patch_size=cfg.patch_size, in_chans=cfg.in_chans, embed_dim=cfg.embed_dim,
                depth=cfg.depth, num_heads=cfg.num_heads, mlp_ratio=cfg.mlp_ratio, qkv_bias=True, num_classes=0,
                global_pool="token", class_token=True, drop_path_rate=0.0)


def timm_vit(encoder: ViTEncoder):
    """timm's ``VisionTransformer`` holding ``encoder``'s weights (frozen, eval)."""
    from spa_lite.model.timm_compat import import_timm

    import_timm()
    from timm.models.vision_transformer import VisionTransformer

    model = VisionTransformer(**timm_kwargs(encoder.config))
    model.load_state_dict(to_timm_state_dict(encoder), strict=True)
    return freeze(model)


def vit_encoder_from_timm(state: dict[str, torch.Tensor], cfg: EncoderConfig) -> ViTEncoder:
    enc = ViTEncoder(dataclasses.replace(cfg))
    enc.load_state_dict(from_timm_state_dict(state, cfg), strict=True)
    return freeze(enc)


__all__ = ["to_timm_state_dict", "from_timm_state_dict", "timm_kwargs", "timm_vit", "vit_encoder_from_timm",
           "sincos_pos_embed"]
