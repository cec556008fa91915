"""Volume heads (paper Sec. 2.3): a shallow 3D CNN φ(V) → SDF S [B,1,X,Y,Z], SH coefficients
K [B, 3·(l_max+1)², X,Y,Z] and semantic features F [B, C, X,Y,Z] — decoded once per volume,
not per sample point with an MLP as in Ponder (benchmarks/bench_render.py measures both).

SH parametrisation (a reparametrisation of the last conv; the colour formula stays the paper's
c = Sigmoid(Σ k·Y(d))): the DC coefficient k_0^0 is ``sh_scale`` × its conv output, so with
``sh_scale = 1/C0`` a unit output moves the colour logit by 1 (Y_0^0 = C0 = 0.282 would shrink it).
``sh_scale_terms="dc"`` (default) scales only the DC terms and starts the l ≥ 1 outputs at exactly
zero (zero weights and bias), so a view-dependent colour has to be learned from the data.
``"all"`` is the kit's earlier behaviour: every coefficient scaled by 1/C0, which gives the l = 1, 2
basis terms gains of 1.7–3.9 from the first step — measured as a scene-independent "colour from
the view direction" shortcut (issue 9: at step 300 the colour logit's spread was 0.58 from l ≥ 1
against 0.21 from DC, and zeroing l ≥ 1 raised held-out PSNR).
"""
from __future__ import annotations

from typing import Literal

import torch
import torch.nn as nn
import torch.nn.functional as F

from spa_lite.render.sh import num_sh_basis
from spa_lite.utils.validate import check_choice, check_range

ShScaleTerms = Literal["dc", "all"]


def sh_gain(l_max: int, sh_scale: float, terms: ShScaleTerms = "dc") -> torch.Tensor:
    """Per-channel gain [3·(l_max+1)²] of the SH outputs (layout [R(all basis), G(...), B(...)])."""
    check_choice("sh_scale_terms", terms, ["dc", "all"])
    n = num_sh_basis(l_max)
    gain = torch.full((3, n), float(sh_scale))
    if terms == "dc":
        gain[:, 1:] = 1.0
    return gain.flatten()


class VolumeHeads(nn.Module):
    def __init__(self, dim: int, hidden_dim: int, l_max: int = 2, semantic_dim: int = 16,
                 sdf_init_bias: float = 0.0, sh_scale: float = 1.0, sh_scale_terms: ShScaleTerms = "dc") -> None:
        super().__init__()
        check_range("head_hidden", hidden_dim, 1, integer=True)
        check_range("semantic_dim", semantic_dim, 0, integer=True)
        self.sh_dim = 3 * num_sh_basis(l_max)
        self.semantic_dim = semantic_dim
        self.register_buffer("sh_gain", sh_gain(l_max, sh_scale, sh_scale_terms), persistent=False)
        self.trunk = nn.Sequential(nn.Conv3d(dim, hidden_dim, 3, padding=1), nn.GELU())
        self.out = nn.Conv3d(hidden_dim, 1 + self.sh_dim + semantic_dim, 1)
        with torch.no_grad():
            self.out.bias.zero_()
            self.out.bias[0] = sdf_init_bias
            if sh_scale_terms == "dc":  # l >= 1 outputs start at exactly zero
                n = num_sh_basis(l_max)
                self.out.weight[[1 + c * n + k for c in range(3) for k in range(1, n)]] = 0.0

    def forward(self, volume: torch.Tensor) -> dict[str, torch.Tensor | None]:
        """[B, dim, X, Y, Z] → ``sdf`` [B, 1, ...], ``sh`` [B, sh_dim, ...], ``semantic`` [B, C, ...] or None."""
        hidden = self.trunk(volume)
        # the 1×1×1 output convolution as a matmul over channels-last features (stock conv3d takes a
        # slow non-mkldnn path for it); the outputs are [B, C, X, Y, Z] views of channels-last memory,
        # the layout the renderer samples from
        w = self.out.weight.view(self.out.out_channels, -1)
        y = F.linear(hidden.permute(0, 2, 3, 4, 1), w, self.out.bias).permute(0, 4, 1, 2, 3)
        sdf, sh, sem = torch.split(y, [1, self.sh_dim, self.semantic_dim], dim=1)
        sh = sh * self.sh_gain.to(sh.dtype).view(1, -1, 1, 1, 1)
        return {"sdf": sdf, "sh": sh, "semantic": sem if self.semantic_dim else None}


__all__ = ["VolumeHeads", "sh_gain", "ShScaleTerms"]
