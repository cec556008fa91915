"""Ray samplers: stratified uniform samples in [near, far] and NeuS importance sampling.

Paper (Appendix E.2): 72 uniform + 24 importance samples per ray. NeuS's ``up_sample`` draws
the importance samples in a few rounds from the weights of the current SDF with a fixed,
doubling sharpness (64 · 2^i in NeuS); we do the same with the discrete alpha of
:func:`spa_lite.render.neus.neus_alpha` (no gradient flows through the sample positions).
"""
from __future__ import annotations

from typing import Callable

import torch

from spa_lite.render.opacity import neus_alpha, neus_weights


def uniform_samples(nears: torch.Tensor, fars: torch.Tensor, n: int, jitter: bool = False,
                    generator: torch.Generator | None = None) -> torch.Tensor:
    """Stratified ``t`` [B, R, n] in [near, far]: one sample per equal bin, at the bin centre
    (``jitter=False``) or uniformly inside it (training)."""
    i = torch.arange(n, device=nears.device, dtype=nears.dtype)
    if jitter:
        u = torch.rand(*nears.shape, n, device=nears.device, dtype=nears.dtype, generator=generator)
    else:
        u = torch.full((*nears.shape, n), 0.5, device=nears.device, dtype=nears.dtype)
    return nears[..., None] + (fars - nears)[..., None] * (i + u) / n


def sample_pdf(t: torch.Tensor, weights: torch.Tensor, n: int, jitter: bool = False,
               generator: torch.Generator | None = None) -> torch.Tensor:
    """Inverse-CDF samples [..., n] from piecewise-constant ``weights`` [..., S-1] on the
    intervals of sorted ``t`` [..., S]."""
    w = weights + 1e-5  # rays with zero weight fall back to uniform
    pdf = w / w.sum(-1, keepdim=True)
    cdf = torch.cat([torch.zeros_like(pdf[..., :1]), pdf.cumsum(-1)], -1).clamp(max=1.0)  # [..., S]
    if jitter:
        u = torch.rand(*cdf.shape[:-1], n, device=t.device, dtype=t.dtype, generator=generator)
    else:
        u = (torch.arange(n, device=t.device, dtype=t.dtype) + 0.5) / n
        u = u.expand(*cdf.shape[:-1], n).contiguous()
    idx = torch.searchsorted(cdf.contiguous(), u.contiguous(), right=True)
    lo = (idx - 1).clamp(0, t.shape[-1] - 1)
    hi = idx.clamp(0, t.shape[-1] - 1)
    c0, c1 = torch.gather(cdf, -1, lo), torch.gather(cdf, -1, hi)
    t0, t1 = torch.gather(t, -1, lo), torch.gather(t, -1, hi)
    frac = torch.where(c1 - c0 > 1e-8, (u - c0) / (c1 - c0), torch.zeros_like(u))
    return t0 + frac * (t1 - t0)


@torch.no_grad()
def neus_importance(t: torch.Tensor, sdf_fn: Callable[[torch.Tensor], torch.Tensor], n_importance: int,
                    steps: int = 2, base_inv_s: float = 64.0, jitter: bool = False,
                    generator: torch.Generator | None = None) -> torch.Tensor:
    """Add ``n_importance`` samples to sorted ``t`` [B, R, S] in ``steps`` rounds (NeuS up-sampling).

    ``sdf_fn`` maps ``t`` [B, R, S'] to SDF values [B, R, S']. Round ``i`` uses sharpness
    ``base_inv_s * 2**i``. Returns sorted ``t`` [B, R, S + n_importance].
    """

    if n_importance <= 0:
        return t
    steps = max(1, min(steps, n_importance))
    per = [n_importance // steps + (1 if i < n_importance % steps else 0) for i in range(steps)]
    sdf = sdf_fn(t)
    for i, k in enumerate(per):
        inv_s = torch.tensor(base_inv_s * 2 ** i, device=t.device, dtype=t.dtype)
        w = neus_weights(neus_alpha(sdf, inv_s))
        new_t = sample_pdf(t, w, k, jitter=jitter, generator=generator)
        t, order = torch.sort(torch.cat([t, new_t], -1), -1)
        sdf = torch.gather(torch.cat([sdf, sdf_fn(new_t)], -1), -1, order)
    return t


__all__ = ["uniform_samples", "sample_pdf", "neus_importance"]
