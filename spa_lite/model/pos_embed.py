"""Fixed 2-D sine-cosine position embeddings (MAE, ``util/pos_embed.py``), as pure functions."""
from __future__ import annotations

import torch


def sincos_1d(dim: int, pos: torch.Tensor) -> torch.Tensor:
    """[M] positions → [M, dim] embedding (dim even): half sin, half cos."""
    if dim % 2:
        raise ValueError(f"dim={dim} must be even")
    omega = torch.arange(dim // 2, dtype=torch.float64, device=pos.device) / (dim / 2.0)
    omega = 1.0 / 10000**omega  # [dim/2]
    out = pos.reshape(-1).to(torch.float64)[:, None] * omega[None]  # [M, dim/2]
    return torch.cat([torch.sin(out), torch.cos(out)], dim=1).float()


def sincos_2d(dim: int, grid_h: int, grid_w: int, device=None) -> torch.Tensor:
    """[grid_h*grid_w, dim] embedding, row-major over (h, w); dim divisible by 4."""
    if dim % 4:
        raise ValueError(f"embed_dim={dim} must be divisible by 4 for 2-D sin-cos embeddings")
    gh = torch.arange(grid_h, dtype=torch.float64, device=device)
    gw = torch.arange(grid_w, dtype=torch.float64, device=device)
    hh, ww = torch.meshgrid(gh, gw, indexing="ij")
    # MAE convention: first half encodes w, second half h
    return torch.cat([sincos_1d(dim // 2, ww), sincos_1d(dim // 2, hh)], dim=1)
