"""Readouts: how a frozen ViT's tokens become the one feature vector a probe or a policy reads (issue 26).

- ``cls`` — the [CLS] token, [D] (the paper's and VC-1's read-out; the default everywhere);
- ``mean`` — the mean patch token, [D];
- ``grid:K`` — the patch tokens average-pooled on a K×K grid of the image (row-major) and
  concatenated, [K²·D]; ``grid2x2`` is the pose probe's older name of ``grid:2``.

At this scale pre-training moved position information out of [CLS] into the patch tokens (issue 26's
ridge regression from frozen features to the Meta-World hand position), so a result's readout is part of
its identity. An encoder spec names one with a suffix, ``SPEC@READOUT`` (``zoo:mae-tiny-5k@grid:2``),
which every embodied evaluation accepts through :func:`spa_lite.embodied.controls.load_feature_encoder`:
the spec, and so the method name and every cache key, then carries it. (A learned attentive pooling,
trained with the policy, is not built yet.)
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

DEFAULT_READOUT = "cls"
ALIASES = {"grid2x2": "grid:2"}
_GRID = re.compile(r"^grid:([1-9][0-9]*)$")
ALLOWED = "cls, mean or grid:K (K >= 1; grid2x2 = grid:2)"


def parse_readout(readout: str, name: str = "readout") -> tuple[str, int]:
    """``(kind, K)``: ``("cls", 0)``, ``("mean", 0)`` or ``("grid", K)``; anything else is refused naming ``name``."""
    r = ALIASES.get(str(readout), str(readout))
    if r in ("cls", "mean"):
        return r, 0
    m = _GRID.match(r)
    if m:
        return "grid", int(m.group(1))
    raise ValueError(f"{name}={readout!r} is not a readout; allowed: {ALLOWED}")


def canonical(readout: str) -> str:
    kind, k = parse_readout(readout)
    return f"grid:{k}" if kind == "grid" else kind


def grid_pool(patch_tokens: torch.Tensor, cells: int = 2) -> torch.Tensor:
    """Patch tokens [B, N, D] of a square patch grid → [B, cells²·D]: the mean token of each of
    cells × cells image regions (row-major), concatenated."""
    b, n, d = patch_tokens.shape
    side = math.isqrt(n)
    if side * side != n or side < cells:
        raise ValueError(f"patch tokens={n} do not form a square grid of at least {cells}x{cells}; "
                         f"allowed: a square image whose side is >= {cells} patches")
    grid = patch_tokens.transpose(1, 2).reshape(b, d, side, side)  # [B, D, h, w], tokens row-major
    pooled = F.adaptive_avg_pool2d(grid, cells)  # [B, D, cells, cells]
    return pooled.flatten(2).transpose(1, 2).reshape(b, cells * cells * d)  # [B, cells²·D]


def apply_readout(out: dict[str, torch.Tensor], readout: str) -> torch.Tensor:
    """The readout [B, F] of ``forward_features`` output (``cls`` [B, D], ``patch_tokens`` [B, N, D])."""
    kind, k = parse_readout(readout)
    if kind == "cls":
        return out["cls"]
    if kind == "mean":
        return out["patch_tokens"].mean(dim=1)
    return grid_pool(out["patch_tokens"], k)


def readout_dim(embed_dim: int, readout: str) -> int:
    kind, k = parse_readout(readout)
    return embed_dim * (k * k if kind == "grid" else 1)


def split_spec(spec: str) -> tuple[str, str]:
    """``"zoo:x@grid:2"`` → ``("zoo:x", "grid:2")``; a spec without a readout suffix → ``(spec, "cls")``.
    Only a suffix that parses as a readout is split off, so a path holding ``@`` stays whole."""
    s = str(spec)
    base, sep, tail = s.rpartition("@")
    if sep and base:
        try:
            return base, canonical(tail)
        except ValueError:
            if _looks_like_readout(tail):
                raise ValueError(f"encoder={s!r}: readout {tail!r} is not one; allowed after '@': {ALLOWED}") from None
    return s, DEFAULT_READOUT


def _looks_like_readout(tail: str) -> bool:
    return tail.startswith(("grid", "cls", "mean"))


def with_readout(spec: str, readout: str) -> str:
    """An encoder spec that reads ``readout`` (the plain spec for ``cls``); refuses a spec that names another."""
    base, current = split_spec(spec)
    r = canonical(readout)
    if current != DEFAULT_READOUT and current != r:
        raise ValueError(f"encoder={spec!r} names readout {current!r} and readout={readout!r} asks for another; "
                         f"allowed: one of them")
    return base if r == DEFAULT_READOUT else f"{base}@{r}"


@dataclass(frozen=True)
class ReadoutConfig:
    """What the embodied code reads from an encoder's config, plus the readout (part of the fingerprint)."""

    img_size: int
    patch_size: int
    embed_dim: int  # the readout's width
    readout: str
    encoder: str  # repr of the wrapped encoder's config


class ReadoutEncoder(nn.Module):
    """A frozen encoder whose policy feature is ``readout``: ``forward_features`` returns ``cls`` (the
    feature the embodied policies read — for ``mean`` / ``grid:K`` the readout, as the raw-pixel
    control's), ``readout`` (the same) and the untouched ``patch_tokens`` and ``token_cls``."""

    def __init__(self, encoder: nn.Module, readout: str) -> None:
        super().__init__()
        self.encoder = encoder
        self.readout = canonical(readout)
        c = encoder.config
        self.embed_dim = readout_dim(encoder.embed_dim, self.readout)
        self.config = ReadoutConfig(c.img_size, c.patch_size, self.embed_dim, self.readout, repr(c))

    def forward_features(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        out = self.encoder.forward_features(images)
        f = apply_readout(out, self.readout)
        return {"cls": f, "readout": f, "token_cls": out["cls"], "patch_tokens": out["patch_tokens"]}

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.forward_features(images)["readout"]


__all__ = ["DEFAULT_READOUT", "parse_readout", "canonical", "grid_pool", "apply_readout", "readout_dim", "split_spec",
           "with_readout", "ReadoutEncoder", "ReadoutConfig"]
