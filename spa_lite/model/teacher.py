"""Frozen semantic teachers: what the rendered semantic features are trained to match (paper Sec. 2.4).

The paper distils AM-RADIO's image features (1280 channels), downloaded from a model hub — not
possible here. A teacher is any frozen ``nn.Module`` whose ``forward(images, semantic=None)``
maps images [N, 3, H, W] in [0, 1] (and optionally the ground-truth class map [N, H, W]) to a
feature map [N, C, h, w]; :func:`teacher_features_at_rays` samples it bilinearly at the rays'
pixel centres (``align_corners=False``).

- ``ClassEmbeddingTeacher`` (the offline default): a fixed, seeded random embedding of the
  ground-truth semantic class ids — orthonormal directions when C ≥ number of classes, random
  unit directions otherwise, scaled by √C so each channel has unit mean square. This is
  **privileged label information**, not RADIO's image features: it teaches the volume the
  dataset's semantic classes, with none of RADIO's open-world knowledge.
- ``RandomConvTeacher``: an image-only option, a frozen seeded random conv net (no labels used);
  its features are local colour/texture statistics, far weaker than RADIO's.
"""
from __future__ import annotations

from typing import Literal

import torch
import torch.nn as nn
import torch.nn.functional as F

from spa_lite.render.rays import Rays
from spa_lite.utils.validate import check_choice, check_range

TeacherKind = Literal["class_embedding", "random_conv"]


def _seeded(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


class ClassEmbeddingTeacher(nn.Module):
    uses_labels = True

    def __init__(self, num_classes: int, dim: int, seed: int = 0) -> None:
        super().__init__()
        check_range("num_classes", num_classes, 1, integer=True)
        check_range("semantic_dim", dim, 1, integer=True)
        g = _seeded(seed)
        a = torch.randn(max(dim, num_classes), max(dim, num_classes), generator=g)
        if dim >= num_classes:
            q, _ = torch.linalg.qr(a[:dim, :num_classes])  # [dim, classes], orthonormal columns
            emb = q.t()
        else:
            emb = F.normalize(a[:num_classes, :dim], dim=1)
        self.num_classes = num_classes
        self.register_buffer("embedding", emb * dim ** 0.5)  # [classes, dim]

    def lookup(self, semantic: torch.Tensor) -> torch.Tensor:
        """Class ids [...] → features [..., C]."""
        if semantic.numel() and (int(semantic.min()) < 0 or int(semantic.max()) >= self.num_classes):
            raise ValueError(f"semantic ids in [{int(semantic.min())}, {int(semantic.max())}] are outside "
                             f"[0, num_classes={self.num_classes})")
        return self.embedding[semantic]

    def forward(self, images: torch.Tensor, semantic: torch.Tensor | None = None) -> torch.Tensor:
        if semantic is None:
            raise ValueError("ClassEmbeddingTeacher needs the ground-truth semantic map")
        return self.lookup(semantic).permute(0, 3, 1, 2)  # [N, C, H, W]


class RandomConvTeacher(nn.Module):
    uses_labels = False

    def __init__(self, dim: int, seed: int = 0, hidden: int = 32) -> None:
        super().__init__()
        check_range("semantic_dim", dim, 1, integer=True)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.net = nn.Sequential(nn.Conv2d(3, hidden, 5, padding=2), nn.GELU(),
                                     nn.Conv2d(hidden, dim, 3, padding=1))
        for p in self.parameters():
            p.requires_grad_(False)

    def forward(self, images: torch.Tensor, semantic: torch.Tensor | None = None) -> torch.Tensor:
        y = self.net(images * 2.0 - 1.0)
        return (y - y.mean(1, keepdim=True)) / (y.std(1, keepdim=True) + 1e-6)  # per-pixel normalised [N, C, H, W]


def build_teacher(kind: TeacherKind, dim: int, num_classes: int, seed: int = 0) -> nn.Module:
    check_choice("teacher", kind, ["class_embedding", "random_conv"])
    t = ClassEmbeddingTeacher(num_classes, dim, seed) if kind == "class_embedding" else RandomConvTeacher(dim, seed)
    return t.eval()


@torch.no_grad()
def teacher_features_at_rays(teacher: nn.Module, rgb: torch.Tensor, semantic: torch.Tensor | None,
                             rays: Rays) -> torch.Tensor:
    """Teacher features at the rays' pixels: ``rgb`` [B, V, 3, H, W], ``semantic`` [B, V, H, W] → [B, R, C]."""
    b, v, _, h, w = rgb.shape
    if isinstance(teacher, ClassEmbeddingTeacher):  # exact pixel lookup == bilinear at pixel centres
        flat = rays.view_index * (h * w) + rays.pixels[..., 0] * w + rays.pixels[..., 1]
        return teacher.lookup(torch.gather(semantic.reshape(b, -1), 1, flat))
    sem = None if semantic is None else semantic.flatten(0, 1)
    fmap = teacher(rgb.flatten(0, 1), sem)  # [B*V, C, h', w']
    c = fmap.shape[1]
    uv = torch.stack([(rays.pixels[..., 1] + 0.5) / w, (rays.pixels[..., 0] + 0.5) / h], -1) * 2 - 1  # [B, R, 2]
    out = torch.zeros(b, rays.num_rays, c, device=rgb.device, dtype=fmap.dtype)
    fmap = fmap.reshape(b, v, c, *fmap.shape[-2:])
    for i in range(v):  # sample each view's map at its own rays
        sel = rays.view_index == i  # [B, R]
        g = torch.where(sel[..., None], uv, torch.zeros_like(uv))[:, :, None]  # [B, R, 1, 2]
        s = F.grid_sample(fmap[:, i], g, mode="bilinear", align_corners=False)[..., 0].transpose(1, 2)
        out = torch.where(sel[..., None], s, out)
    return out


__all__ = ["ClassEmbeddingTeacher", "RandomConvTeacher", "build_teacher", "teacher_features_at_rays", "TeacherKind"]
