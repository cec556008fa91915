"""Multi-view deformable attention in pure PyTorch (paper Sec. 2.2; Deformable DETR, BEVFormer).

Each voxel query is projected into every view (reference point, in pixels of the view's feature
map). Per head it samples ``num_points`` locations around the reference point with learned
offsets (``F.grid_sample``, bilinear, ``align_corners=False`` with pixel centres at integer + 0.5)
and mixes them with attention weights that are softmaxed jointly over (views × points) of the
views that see the voxel; views that do not see it get zero weight. A voxel that no view sees
gets a learned ``empty`` feature instead — explicitly, not a 0/0.

Logits come from the query alone, as in Deformable DETR and the reference code's MSDeformAttn
(default). The query-only term is the same for every view, so the visible views then share each
point's weight equally (BEVFormer's spatial cross-attention averages the views that hit a query
likewise). ``key_from_values=True`` adds the dot product of the projected query with the sampled
value, making the multi-view features keys as well as values and the view weighting
content-dependent; it costs ~17 % of a tiny SPA step on CPU.

Offsets are initialised as a ring (Deformable DETR): head h points along angle 2πh/heads,
point p at radius p + 1 pixels. The reference code uses a CUDA kernel; this runs anywhere.
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from spa_lite.utils.validate import check_range


class MultiViewDeformableAttention(nn.Module):
    def __init__(self, dim: int, value_dim: int, num_heads: int = 4, num_points: int = 4,
                 key_from_values: bool = False) -> None:
        super().__init__()
        check_range("num_heads", num_heads, 1, integer=True)
        check_range("num_points", num_points, 1, integer=True)
        if dim % num_heads:
            raise ValueError(f"volume dim={dim} must be divisible by attn_heads={num_heads}")
        self.dim, self.num_heads, self.num_points = dim, num_heads, num_points
        self.head_dim = dim // num_heads
        self.key_from_values = key_from_values
        self.value_proj = nn.Conv2d(value_dim, dim, 1)  # on the feature maps, before sampling
        self.sampling_offsets = nn.Linear(dim, num_heads * num_points * 2)
        self.attention_logits = nn.Linear(dim, num_heads * num_points)
        self.query_proj = nn.Linear(dim, dim) if key_from_values else None
        self.output_proj = nn.Linear(dim, dim)
        self.empty = nn.Parameter(torch.zeros(dim))  # feature of voxels that no view sees
        self._reset_parameters()

    def _reset_parameters(self) -> None:
        nn.init.zeros_(self.sampling_offsets.weight)
        theta = torch.arange(self.num_heads, dtype=torch.float32) * (2.0 * math.pi / self.num_heads)
        ring = torch.stack([theta.cos(), theta.sin()], -1)  # [heads, 2]
        ring = ring / ring.abs().max(-1, keepdim=True).values
        ring = ring[:, None, :] * torch.arange(1, self.num_points + 1, dtype=torch.float32)[None, :, None]
        with torch.no_grad():
            self.sampling_offsets.bias.copy_(ring.flatten())
        nn.init.zeros_(self.attention_logits.weight)
        nn.init.zeros_(self.attention_logits.bias)
        nn.init.xavier_uniform_(self.output_proj.weight)
        nn.init.zeros_(self.output_proj.bias)
        nn.init.normal_(self.empty, std=0.02)

    def forward(self, queries: torch.Tensor, ref_uv: torch.Tensor, visible: torch.Tensor,
                feature_maps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``queries`` [B, M, dim], reference points ``ref_uv`` [B, V, M, 2] in pixels (u, v),
        ``visible`` [B, V, M] bool, ``feature_maps`` [B, V, C, H, W].

        Returns the attended features [B, M, dim] (after ``output_proj``) and ``seen`` [B, M].
        """
        b, m, _ = queries.shape
        _, v, c, h, w = feature_maps.shape
        nh, npt, hd = self.num_heads, self.num_points, self.head_dim
        value = self.value_proj(feature_maps.reshape(b * v, c, h, w))  # [B*V, dim, H, W]
        value = value.reshape(b * v * nh, hd, h, w)
        off = self.sampling_offsets(queries).reshape(b, 1, m, nh, npt, 2)
        loc = ref_uv[:, :, :, None, None, :] + off  # [B, V, M, heads, P, 2] pixels
        size = torch.tensor([w, h], device=loc.device, dtype=loc.dtype)
        grid = loc / size * 2.0 - 1.0  # align_corners=False: pixel edge 0 → -1, centre j+0.5
        grid = grid.permute(0, 1, 3, 2, 4, 5).reshape(b * v * nh, m, npt, 2)
        sampled = F.grid_sample(value, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
        sampled = sampled.reshape(b, v, nh, hd, m, npt)  # [B, V, heads, d_h, M, P]
        # logits in the layout of `sampled` ([B, V, heads, M, P]); elementwise ops instead of
        # einsum, which would run 10^5 tiny batched matmuls on CPU
        logits = self.attention_logits(queries).reshape(b, m, nh, npt).permute(0, 2, 1, 3)[:, None]  # [B, 1, h, M, P]
        if self.query_proj is not None:
            q = self.query_proj(queries).reshape(b, m, nh, hd).permute(0, 2, 3, 1)[:, None, ..., None]  # [B,1,h,dh,M,1]
            logits = logits + (q * sampled).sum(3) / math.sqrt(hd)  # [B, V, heads, M, P]
        logits = logits.expand(b, v, nh, m, npt)
        logits = logits.masked_fill(~visible[:, :, None, :, None], float("-inf"))
        seen = visible.any(1)  # [B, M]
        logits = torch.where(seen[:, None, None, :, None], logits, torch.zeros_like(logits))  # no all -inf rows
        flat = logits.permute(0, 2, 3, 1, 4).reshape(b, nh, m, v * npt)  # softmax over views × points
        attn = torch.softmax(flat, -1).reshape(b, nh, m, v, npt).permute(0, 3, 1, 2, 4)  # [B, V, heads, M, P]
        out = (sampled * attn[:, :, :, None]).sum(-1).sum(1)  # [B, heads, dh, M]
        out = out.permute(0, 3, 1, 2).reshape(b, m, self.dim)
        out = torch.where(seen[..., None], out, self.empty.to(out.dtype).expand(b, m, -1))
        return self.output_proj(out), seen


__all__ = ["MultiViewDeformableAttention"]
