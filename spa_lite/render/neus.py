"""NeuS volume rendering of SDF / SH-colour / semantic volumes (paper Sec. 2.3, Wang et al. 2021).

For samples t_1 < ... < t_S along a ray with SDF values s_j:

    α_j = max((Φ_s(s_j) − Φ_s(s_{j+1})) / Φ_s(s_j), 0),   Φ_s(x) = sigmoid(s·x)
    T_j = Π_{k<j} (1 − α_k),   w_j = T_j α_j,
    Ĉ = Σ w_j ĉ_j,   D̂ = Σ w_j t_j,   F̂ = Σ w_j f_j.

α_j belongs to the interval [t_j, t_{j+1}]; we attach to it the interval's midpoint depth and the
mean of its two end values (so there are S − 1 weights per ray). NeuS adds 1e-5 to numerator
and denominator: deep inside an object Φ_s(s_j) → 0 and the ratio would be 0/0; α is then
clamped to [0, 1]. The sharpness s is learnable as in NeuS: ``inv_s = exp(10 · variance)``; the
factor 10 makes Adam move it 10× faster than a plain log-parametrisation would.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Literal

import torch
import torch.nn as nn

from spa_lite.render.grid import sample_channels_last, sample_sdf_with_grad, sample_volume
from spa_lite.render.opacity import neus_alpha, neus_weights
from spa_lite.render.rays import Rays
from spa_lite.render.samplers import neus_importance, uniform_samples
from spa_lite.render.sh import ColorMode, num_sh_basis, sh_basis, sh_color_rays
from spa_lite.utils.validate import check_choice, check_range


class Sharpness(nn.Module):
    """Learnable NeuS sharpness ``inv_s = exp(10 · variance)`` (clamped to [1e-6, 1e6])."""

    def __init__(self, init_inv_s: float = 20.0) -> None:
        super().__init__()
        check_range("init_inv_s", init_inv_s, 0, lo_inclusive=False)
        self.variance = nn.Parameter(torch.tensor(math.log(init_inv_s) / 10.0))

    def forward(self) -> torch.Tensor:
        return torch.exp(self.variance * 10.0).clamp(1e-6, 1e6)


@dataclass
class RenderConfig:
    """How rays are sampled and shaded."""

    n_samples: int = 48  # stratified uniform samples per ray (paper: 72)
    n_importance: int = 16  # NeuS importance samples per ray (paper: 24)
    importance_steps: int = 2  # rounds of NeuS up-sampling (sharpness base_inv_s · 2^i)
    base_inv_s: float = 64.0  # sharpness of the first up-sampling round (NeuS: 64)
    l_max: int = 2  # SH degree (paper / reference: 2 → 27 colour channels)
    color_mode: ColorMode = "sh"  # "sh" (paper) or "view_independent" (reference code)
    sdf_gradient: Literal["analytic", "autograd"] = "analytic"  # how ∇s is computed (grid.py)

    def __post_init__(self) -> None:
        check_range("n_samples", self.n_samples, 2, integer=True)
        check_range("n_importance", self.n_importance, 0, integer=True)
        check_range("importance_steps", self.importance_steps, 1, integer=True)
        check_range("base_inv_s", self.base_inv_s, 0, lo_inclusive=False)
        check_range("l_max", self.l_max, 0, 3, integer=True)
        check_choice("color_mode", self.color_mode, ["sh", "view_independent"])
        check_choice("sdf_gradient", self.sdf_gradient, ["analytic", "autograd"])


def render_rays(sdf: torch.Tensor, sh: torch.Tensor, semantic: torch.Tensor | None, bounds: torch.Tensor,
                rays: Rays, inv_s: torch.Tensor, cfg: RenderConfig, jitter: bool = False,
                generator: torch.Generator | None = None, need_grad: bool = True) -> dict[str, torch.Tensor]:
    """Render ``rays`` [B, R] through volumes over the box ``bounds`` [B, 2, 3] (working frame).

    ``sdf`` [B, 1, X, Y, Z], ``sh`` [B, 3·(l_max+1)², X, Y, Z], ``semantic`` [B, C, X, Y, Z] or None.
    Returns ``rgb`` [B, R, 3], ``depth`` [B, R] (ray distance), ``semantic`` [B, R, C], ``acc``
    [B, R] (Σ w), ``weights`` [B, R, S-1], and per sample ``t``, ``sdf`` [B, R, S] and
    ``sdf_grad`` [B, R, S, 3] (None when ``need_grad`` is False) for the losses.
    """
    b, r = rays.nears.shape
    o, d = rays.origins, rays.directions

    def points(t):  # [B, R, S] → [B, R*S, 3]
        return (o[:, :, None] + t[..., None] * d[:, :, None]).reshape(b, -1, 3)

    # the analytic ∇s comes with the shared-corner sampling of every volume in one channels-last
    # pass (grid.py); the "autograd" gradient option keeps stock grid_sample throughout
    shared = cfg.sdf_gradient == "analytic" or not need_grad
    sdf_cl = sdf.detach().permute(0, 2, 3, 4, 1)  # [B, X, Y, Z, 1]

    def sdf_at(t):
        if shared:
            return sample_channels_last(sdf_cl, points(t), bounds)[0][..., 0].reshape(t.shape)
        return sample_volume(sdf.detach(), points(t), bounds)[..., 0].reshape(t.shape)

    t = uniform_samples(rays.nears, rays.fars, cfg.n_samples, jitter=jitter, generator=generator)
    t = neus_importance(t, sdf_at, cfg.n_importance, cfg.importance_steps, cfg.base_inv_s, jitter, generator)
    s_count = t.shape[-1]
    p = points(t)
    n_sh, n_sem = sh.shape[1], 0 if semantic is None else semantic.shape[1]
    if n_sh != 3 * num_sh_basis(cfg.l_max):
        raise ValueError(f"sh volume has {n_sh} channels != 3 * (l_max + 1)**2 = {3 * num_sh_basis(cfg.l_max)} "
                         f"for l_max={cfg.l_max}")
    # split, not slices: the backward of a split is one concatenation, that of each slice a zero-filled copy
    if shared:
        parts = [sdf, sh] + ([] if semantic is None else [semantic])
        vol = torch.cat([x.permute(0, 2, 3, 4, 1) for x in parts], -1).contiguous()  # [B, X, Y, Z, 1 + C_sh + C]
        # the SH block comes out as colour logits Σ k·Y(d) (the basis once per ray; "view_independent"
        # sums the raw coefficients: a basis of ones)
        basis = sh_basis(d, cfg.l_max) if cfg.color_mode == "sh" else torch.ones_like(d[..., :1]).expand(
            -1, -1, n_sh // 3)
        values, grad = sample_channels_last(vol, p, bounds, with_grad=need_grad, basis=basis, sh_start=1)
        s, logits, f_sem = values.reshape(b, r, s_count, -1).split([1, 3, n_sem], -1)
        color = torch.sigmoid(logits)  # [B, R, S, 3]
    else:
        s, grad = sample_sdf_with_grad(sdf, p, bounds, mode=cfg.sdf_gradient, with_grad=need_grad)
        feats = sh if semantic is None else torch.cat([sh, semantic], 1)
        values = torch.cat([s[..., None], sample_volume(feats, p, bounds)], -1)  # [B, R·S, 1 + C_sh + C]
        s, k, f_sem = values.reshape(b, r, s_count, -1).split([1, n_sh, n_sem], -1)
        color = sh_color_rays(k, d, cfg.l_max, cfg.color_mode)  # [B, R, S, 3]
    s = s[..., 0]  # [B, R, S]
    w = neus_weights(neus_alpha(s, inv_s))  # [B, R, S-1]
    # interval j gets the mean of its end values: Σ_j w_j (v_j + v_{j+1}) / 2 = Σ_k v_k ω_k with
    # per-sample ω_k = (w_{k-1} + w_k) / 2 — cheaper than slicing the [B, R, S, C] features
    zero = torch.zeros_like(w[..., :1])
    ws = 0.5 * (torch.cat([w, zero], -1) + torch.cat([zero, w], -1))  # [B, R, S]
    out = {
        "rgb": (ws[..., None] * color).sum(2),
        "depth": (ws * t).sum(2),
        "acc": w.sum(2),
        "weights": w,
        "t": t,
        "sdf": s,
        "sdf_grad": None if grad is None else grad.reshape(b, r, s_count, 3),
    }
    out["semantic"] = None if semantic is None else (ws[..., None] * f_sem).sum(2)
    return out


def render_in_chunks(fn: Callable[[Rays], dict[str, torch.Tensor]], rays: Rays, chunk: int,
                     keys: tuple[str, ...] = ("rgb", "depth", "acc", "semantic")) -> dict[str, torch.Tensor]:
    """Call ``fn`` on slices of at most ``chunk`` rays per sample and concatenate ``keys`` along R."""
    check_range("chunk", chunk, 1, integer=True)
    parts: dict[str, list[torch.Tensor]] = {k: [] for k in keys}
    for start in range(0, rays.num_rays, chunk):
        out = fn(rays.slice(start, start + chunk))
        for k in keys:
            if out.get(k) is not None:
                parts[k].append(out[k])
    return {k: torch.cat(v, 1) for k, v in parts.items() if v}

__all__ = ["neus_alpha", "neus_weights", "Sharpness", "RenderConfig", "render_rays", "render_in_chunks"]
