"""NeuS's discrete opacity and weights, shared by the renderer and the importance sampler.

For samples t_1 < ... < t_S along a ray with SDF values s_j (Wang et al. 2021, eq. 13):

    α_j = max((Φ_s(s_j) − Φ_s(s_{j+1})) / Φ_s(s_j), 0),   Φ_s(x) = sigmoid(s·x),
    w_j = α_j Π_{k<j} (1 − α_k).

Kept apart from ``neus.py`` so that ``samplers.py`` (upstream of the renderer, as in nerfstudio)
needs nothing from the renderer.
"""
from __future__ import annotations

import torch


def neus_alpha(sdf: torch.Tensor, inv_s: torch.Tensor) -> torch.Tensor:
    """Discrete NeuS opacity of each interval: ``sdf`` [..., S] → α [..., S-1] in [0, 1]."""
    prev_cdf = torch.sigmoid(sdf[..., :-1] * inv_s)
    next_cdf = torch.sigmoid(sdf[..., 1:] * inv_s)
    return ((prev_cdf - next_cdf + 1e-5) / (prev_cdf + 1e-5)).clamp(0.0, 1.0)


def neus_weights(alpha: torch.Tensor) -> torch.Tensor:
    """w_j = α_j Π_{k<j}(1 − α_k): α [..., S-1] → weights [..., S-1]."""
    trans = torch.cumprod(torch.cat([torch.ones_like(alpha[..., :1]), 1.0 - alpha + 1e-7], -1), -1)[..., :-1]
    return alpha * trans
