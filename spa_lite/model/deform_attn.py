"""Multi-view deformable attention (paper Sec. 2.2; Deformable DETR, BEVFormer).

Each voxel query is projected into every view (reference point, in pixels of the view's feature
map). Per head it samples ``num_points`` locations around the reference point with learned
offsets (bilinear, ``align_corners=False`` with pixel centres at integer + 0.5, zero padding)
and mixes them with attention weights that are softmaxed jointly over (views × points) of the
views that see the voxel; views that do not see it get zero weight. A voxel that no view sees
gets a learned ``empty`` feature instead — explicitly, not a 0/0.

Logits come from the query alone, as in Deformable DETR and the reference code's MSDeformAttn
(default). The query-only term is the same for every view, so the visible views then share each
point's weight equally (BEVFormer's spatial cross-attention averages the views that hit a query
likewise). ``key_from_values=True`` adds the dot product of the projected query with the sampled
value (/ √head_dim), making the multi-view features keys as well as values and the view
weighting content-dependent.

Offsets are initialised as a ring (Deformable DETR): head h points along angle 2πh/heads,
point p at radius p + 1 pixels. The reference code uses a CUDA kernel; this runs anywhere.

Three implementations of the same maths, picked automatically (``spa_lite.kernels``):

- the fused C++ kernel (CPU): only the (voxel, view) pairs where the view sees the voxel (~26 %
  in the tiny preset), sampling, masked softmax and weighted sum in one pass, forward and backward;
- :func:`attend_pairs` (PyTorch; the fallback and the CUDA path): the same pairs, hand bilinear
  gathers from channels-last maps and a segment softmax;
- :meth:`MultiViewDeformableAttention.forward_dense` (PyTorch): the first implementation, every
  (view, voxel) through ``F.grid_sample`` then masked — kept as the plain definition the others
  are tested against (tests/test_kernels.py, tests/test_volume.py).
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from spa_lite import kernels
from spa_lite.utils.validate import check_range


def attend_pairs(value: torch.Tensor, ref_uv: torch.Tensor, visible: torch.Tensor, offsets: torch.Tensor,
                 logits: torch.Tensor, q: torch.Tensor | None) -> torch.Tensor:
    """Attention over visible (voxel, view) pairs in PyTorch; layouts as the fused kernel's.

    ``value`` [B, V, H, W, D] channels-last, ``ref_uv`` [B, V, M, 2], ``visible`` [B, V, M],
    ``offsets`` [B, M, heads, P, 2], ``logits`` [B, M, heads, P], ``q`` [B, M, heads, d_h]
    (already / √d_h) or None → [B, M, D], zero where no view sees the voxel.
    """
    bsz, v_n, h, w, d = value.shape
    m_n, nh, npt = logits.shape[1:]
    hd = d // nh
    b, m, v = visible.permute(0, 2, 1).nonzero(as_tuple=True)  # pairs, grouped by voxel [N]
    group = b * m_n + m
    loc = ref_uv[b, v, m][:, None, None, :] + offsets[b, m]  # [N, heads, P, 2] pixels
    x, y = loc[..., 0] - 0.5, loc[..., 1] - 0.5  # pixel-centre convention of align_corners=False
    x0, y0 = x.detach().floor(), y.detach().floor()
    fx, fy = x - x0, y - y0
    flat = value.reshape(bsz * v_n * h * w, nh, hd)
    image = (b * v_n + v)[:, None, None]
    head = torch.arange(nh, device=value.device)[None, :, None]
    s = 0
    for dx, dy in ((0, 0), (1, 0), (0, 1), (1, 1)):
        xi, yi = (x0 + dx).long(), (y0 + dy).long()
        inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
        wgt = (fx if dx else 1 - fx) * (fy if dy else 1 - fy) * inside
        rows = flat[(image * h + yi.clamp(0, h - 1)) * w + xi.clamp(0, w - 1), head]  # [N, heads, P, d_h]
        s = s + wgt[..., None] * rows
    lg = logits[b, m]  # [N, heads, P]
    if q is not None:
        lg = lg + (q[b, m][:, :, None, :] * s).sum(-1)
    with torch.no_grad():  # softmax is shift-invariant: any per-voxel stabiliser gives the same values
        top = torch.full((bsz * m_n, nh), -torch.inf, device=value.device, dtype=lg.dtype)
        top = top.scatter_reduce(0, group[:, None].expand(-1, nh), lg.amax(-1), "amax")
    e = torch.exp(lg - top[group][..., None])
    den = torch.zeros(bsz * m_n, nh, device=value.device, dtype=e.dtype).index_add(0, group, e.sum(-1))
    a = e / den[group][..., None]
    out = torch.zeros(bsz * m_n, nh, hd, device=value.device, dtype=s.dtype).index_add(0, group, (a[..., None] * s).sum(2))
    return out.reshape(bsz, m_n, d)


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
        if feature_maps.device.type == "meta":  # shapes only: the pair list is data-dependent
            return self.forward_dense(queries, ref_uv, visible, feature_maps)
        b, m, _ = queries.shape
        _, v, c, h, w = feature_maps.shape
        nh, npt, hd = self.num_heads, self.num_points, self.head_dim
        # the 1×1 value projection as a matmul on channels-last maps: the layout both paths gather from
        value = F.linear(feature_maps.permute(0, 1, 3, 4, 2), self.value_proj.weight.view(self.dim, c),
                         self.value_proj.bias)  # [B, V, H, W, dim]
        off = self.sampling_offsets(queries).view(b, m, nh, npt, 2)
        logits = self.attention_logits(queries).view(b, m, nh, npt)
        q = None
        if self.query_proj is not None:
            q = (self.query_proj(queries) * (1.0 / math.sqrt(hd))).view(b, m, nh, hd)
        if kernels.use_kernels(value, ref_uv, off, logits, q):
            from spa_lite.kernels.functions import deform_attn

            out = deform_attn(value, ref_uv, visible, off, logits, q)
        else:
            out = attend_pairs(value, ref_uv, visible, off, logits, q)
        seen = visible.any(1)  # [B, M]
        out = torch.where(seen[..., None], out, self.empty.to(out.dtype).expand(b, m, -1))
        return self.output_proj(out), seen

    def forward_dense(self, queries: torch.Tensor, ref_uv: torch.Tensor, visible: torch.Tensor,
                      feature_maps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`forward` computed over every (view, voxel) with ``F.grid_sample``, then masked:
        the plain definition (slow on CPU: layout copies and a views × heads × voxels × points
        broadcast cost more than the sampling)."""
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


__all__ = ["MultiViewDeformableAttention", "attend_pairs"]
