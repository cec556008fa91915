"""Volume heads (paper Sec. 2.3): a shallow 3D CNN φ(V) → SDF S [B,1,X,Y,Z], SH coefficients
K [B, 3·(l_max+1)², X,Y,Z] and semantic features F [B, C, X,Y,Z] — decoded once per volume,
not per sample point with an MLP as in Ponder (benchmarks/bench_render.py measures both)."""
from __future__ import annotations

import torch
import torch.nn as nn

from spa_lite.render.sh import num_sh_basis
from spa_lite.utils.validate import check_range


class VolumeHeads(nn.Module):
    def __init__(self, dim: int, hidden_dim: int, l_max: int = 2, semantic_dim: int = 16,
                 sdf_init_bias: float = 0.0, sh_scale: float = 1.0) -> None:
        super().__init__()
        check_range("head_hidden", hidden_dim, 1, integer=True)
        check_range("semantic_dim", semantic_dim, 0, integer=True)
        self.sh_dim = 3 * num_sh_basis(l_max)
        self.semantic_dim = semantic_dim
        self.sh_scale = sh_scale  # SH coefficients = sh_scale × conv output (a reparametrisation, see SPAConfig)
        self.trunk = nn.Sequential(nn.Conv3d(dim, hidden_dim, 3, padding=1), nn.GELU())
        self.out = nn.Conv3d(hidden_dim, 1 + self.sh_dim + semantic_dim, 1)
        with torch.no_grad():
            self.out.bias.zero_()
            self.out.bias[0] = sdf_init_bias

    def forward(self, volume: torch.Tensor) -> dict[str, torch.Tensor | None]:
        """[B, dim, X, Y, Z] → ``sdf`` [B, 1, ...], ``sh`` [B, sh_dim, ...], ``semantic`` [B, C, ...] or None."""
        y = self.out(self.trunk(volume))
        sdf, sh, sem = torch.split(y, [1, self.sh_dim, self.semantic_dim], dim=1)
        return {"sdf": sdf, "sh": sh * self.sh_scale if self.sh_scale != 1.0 else sh, "semantic": sem if self.semantic_dim else None}


__all__ = ["VolumeHeads"]
