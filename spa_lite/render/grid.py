"""Trilinear sampling of [B, C, X, Y, Z] volumes over an axis-aligned box (paper Sec. 2.3, τ(·, p)).

Conventions (written once, here):
- A volume is laid out ``[B, C, X, Y, Z]``; the box is ``bounds`` [B, 2, 3] = (min, max) per
  sample in world (x, y, z) order.
- Voxel ``(i, j, k)`` has its centre at ``min + (i + 0.5) * size`` with ``size = (max - min) / X``
  (and likewise for y, z). That is ``align_corners=False``: the normalised coordinate -1 is the
  box's lower face, not the first voxel centre. Mixing the two conventions is silent, so both
  the stock sampler and the hand-written one here follow it, and tests compare them.
- Outside the box values are clamped (``padding_mode="border"``); the analytic gradient is zero
  along an axis where the sampling clamps (the sampled value is constant there).

SDF gradient for the eikonal term: :func:`sample_sdf_with_grad` computes the trilinear value
*and* its analytic gradient w.r.t. position from the eight corner weights, as ordinary tensor
ops. The gradient is then linear in the volume, so the eikonal loss back-propagates into the
volume with first-order autograd only (no double backward). The alternative ``mode="autograd"``
differentiates stock ``F.grid_sample`` with ``create_graph=True``; torch 2.13 supports its double
backward in 3D (the reference code's custom CUDA sampler predates that). Both agree to 1e-8
(tests/test_render.py). Measured here (1 thread, CPU time, 98k points, value + gradient +
eikonal backward): analytic 28 ms, autograd 103 ms (3.7×); inside a whole training render
(48 + 16 samples, colour and semantics included) the difference shrinks to ~15 %
(``benchmarks/bench_render.py``). ``"analytic"`` is the default.

The renderer samples the SDF, SH and semantic volumes at the same points, so
:func:`sample_channels_last` computes the 8 corners and weights once and reads every channel of a
corner from one channels-last row (the fused C++ kernel of ``spa_lite.kernels`` on CPU; the
PyTorch gather below elsewhere), with channel 0's analytic gradient — instead of one stock
``grid_sample`` per volume whose backward dominated the render (issue 9).
"""
from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F

from spa_lite import kernels
from spa_lite.utils.validate import check_choice



def normalize_points(points: torch.Tensor, bounds: torch.Tensor) -> torch.Tensor:
    """World points [B, M, 3] → box coordinates in [-1, 1] (align_corners=False) [B, M, 3]."""
    lo, hi = bounds[:, None, 0], bounds[:, None, 1]  # [B, 1, 3]
    return (points - lo) / (hi - lo) * 2.0 - 1.0


def sample_volume(volume: torch.Tensor, points: torch.Tensor, bounds: torch.Tensor) -> torch.Tensor:
    """Trilinear values of ``volume`` [B, C, X, Y, Z] at world ``points`` [B, M, 3] → [B, M, C]."""
    g = normalize_points(points, bounds)[..., [2, 1, 0]]  # grid_sample wants (W, H, D) = (z, y, x)
    out = F.grid_sample(volume, g[:, :, None, None, :], mode="bilinear", padding_mode="border",
                        align_corners=False)  # [B, C, M, 1, 1]
    return out[..., 0, 0].transpose(1, 2)


def _trilinear_with_grad(volume: torch.Tensor, points: torch.Tensor, bounds: torch.Tensor
                         ) -> tuple[torch.Tensor, torch.Tensor]:
    """Hand trilinear interpolation of a 1-channel volume plus its analytic spatial gradient."""
    b, c, nx, ny, nz = volume.shape
    assert c == 1, f"SDF volume must have 1 channel, got {c}"
    sizes = torch.tensor([nx, ny, nz], device=points.device, dtype=points.dtype)
    extent = bounds[:, 1] - bounds[:, 0]  # [B, 3]
    u = (points - bounds[:, None, 0]) / extent[:, None] * sizes - 0.5  # continuous voxel index [B, M, 3]
    hi = sizes - 1
    inside = (u >= 0) & (u <= hi)  # where the value varies with position (no clamping)
    uc = torch.minimum(u.clamp(min=0), hi)
    i0 = uc.floor().clamp(max=(hi - 1).clamp(min=0))
    f = uc - i0  # fractional part in [0, 1] [B, M, 3]
    i0 = i0.long()
    i1 = torch.minimum(i0 + 1, hi.long())
    flat = volume.reshape(b, -1)  # [B, X*Y*Z]

    def corner(ix, iy, iz):
        return torch.gather(flat, 1, (ix * ny + iy) * nz + iz)  # [B, M]

    x0, y0, z0 = i0.unbind(-1)
    x1, y1, z1 = i1.unbind(-1)
    fx, fy, fz = f.unbind(-1)
    c000, c001, c010, c011 = corner(x0, y0, z0), corner(x0, y0, z1), corner(x0, y1, z0), corner(x0, y1, z1)
    c100, c101, c110, c111 = corner(x1, y0, z0), corner(x1, y0, z1), corner(x1, y1, z0), corner(x1, y1, z1)
    # interpolate along z, then y, then x; keep the partial results for the gradient
    c00 = c000 + (c001 - c000) * fz
    c01 = c010 + (c011 - c010) * fz
    c10 = c100 + (c101 - c100) * fz
    c11 = c110 + (c111 - c110) * fz
    c0 = c00 + (c01 - c00) * fy
    c1 = c10 + (c11 - c10) * fy
    value = c0 + (c1 - c0) * fx
    dfx = c1 - c0
    dfy = (c01 - c00) * (1 - fx) + (c11 - c10) * fx
    dz0 = (c001 - c000) * (1 - fy) + (c011 - c010) * fy
    dz1 = (c101 - c100) * (1 - fy) + (c111 - c110) * fy
    dfz = dz0 * (1 - fx) + dz1 * fx
    grad_u = torch.stack([dfx, dfy, dfz], dim=-1) * inside  # d value / d index, 0 where clamped
    grad = grad_u * (sizes / extent[:, None])  # chain rule: d index / d world = X / extent
    return value, grad


def sample_sdf_with_grad(sdf: torch.Tensor, points: torch.Tensor, bounds: torch.Tensor,
                         mode: Literal["analytic", "autograd"] = "analytic",
                         with_grad: bool = True) -> tuple[torch.Tensor, torch.Tensor | None]:
    """SDF values [B, M] and ∇_p s [B, M, 3] (world units) at world ``points`` [B, M, 3].

    Both outputs are differentiable w.r.t. ``sdf`` [B, 1, X, Y, Z], so an eikonal loss on the
    gradient trains the volume. ``mode`` picks the analytic trilinear gradient or autograd
    through stock ``grid_sample`` (double backward); they agree (tests/test_render.py).
    """
    check_choice("mode", mode, ["analytic", "autograd"])
    if not with_grad:
        return sample_volume(sdf, points, bounds)[..., 0], None
    if mode == "analytic":
        return _trilinear_with_grad(sdf, points, bounds)
    with torch.enable_grad():
        p = points.detach().requires_grad_(True)
        value = sample_volume(sdf, p, bounds)[..., 0]
        (grad,) = torch.autograd.grad(value.sum(), p, create_graph=sdf.requires_grad)
    return value, grad


def _corner_gather(volume: torch.Tensor, points: torch.Tensor, bounds: torch.Tensor, with_grad: bool
                   ) -> tuple[torch.Tensor, torch.Tensor | None]:
    """PyTorch :func:`sample_channels_last`: corner by corner, one row gather of all C channels
    (``index_select``; its backward is one ``index_add``) times the corner's weight. Never holds more
    than one [B·M, C] corner block, unlike a single [B, M, 8, C] gather."""
    b, nx, ny, nz, c = volume.shape
    sizes = torch.tensor([nx, ny, nz], device=points.device, dtype=points.dtype)
    extent = bounds[:, 1] - bounds[:, 0]  # [B, 3]
    u = (points - bounds[:, None, 0]) / extent[:, None] * sizes - 0.5  # [B, M, 3]
    hi = sizes - 1
    inside = (u >= 0) & (u <= hi)
    uc = torch.minimum(u.clamp(min=0), hi)
    i0 = uc.floor().clamp(max=(hi - 1).clamp(min=0))
    f = (uc - i0).reshape(-1, 3)  # [B·M, 3]
    i0 = i0.long().reshape(-1, 3)
    i1 = torch.minimum(i0 + 1, hi.long())
    base = (torch.arange(b, device=points.device) * (nx * ny * nz)).repeat_interleave(points.shape[1])  # [B·M]
    flat = volume.reshape(-1, c)  # [B·X·Y·Z, C]
    values = grad = None
    for k in range(8):
        bits = ((k >> 2) & 1, (k >> 1) & 1, k & 1)
        ix, iy, iz = ((i1 if bit else i0)[:, a] for a, bit in enumerate(bits))
        fw = [f[:, a] if bit else 1 - f[:, a] for a, bit in enumerate(bits)]  # per-axis weights
        rows = flat.index_select(0, base + (ix * ny + iy) * nz + iz)  # [B·M, C]
        term = rows * (fw[0] * fw[1] * fw[2])[:, None]
        values = term if values is None else values + term
        if with_grad:
            sign = [1.0 if bit else -1.0 for bit in bits]  # d (per-axis weight) / d f
            dw = torch.stack([sign[0] * fw[1] * fw[2], fw[0] * sign[1] * fw[2], fw[0] * fw[1] * sign[2]], -1)
            term = rows[:, :1] * dw
            grad = term if grad is None else grad + term
    values = values.reshape(b, -1, c)
    if not with_grad:
        return values, None
    return values, grad.reshape(b, -1, 3) * inside * (sizes / extent[:, None])


def contract_sh(values: torch.Tensor, basis: torch.Tensor, sh_start: int) -> torch.Tensor:
    """Replace the SH block of ``values`` [B, M, C] (3·n channels from ``sh_start``, layout
    [R(all basis), G(...), B(...)]) by its 3 colour logits Σ_j k_cj Y_j, with ``basis`` [B, R, n] the
    ray's Y(d) and M = R·S points in ray order → [B, M, C − 3n + 3]."""
    b, m, c = values.shape
    r, n = basis.shape[1:]
    head, k, tail = values.split([sh_start, 3 * n, c - sh_start - 3 * n], -1)
    logits = (k.reshape(b, r, m // r, 3, n) * basis[:, :, None, None, :]).sum(-1).reshape(b, m, 3)
    return torch.cat([head, logits, tail], -1)


def sample_channels_last(volume: torch.Tensor, points: torch.Tensor, bounds: torch.Tensor,
                         with_grad: bool = False, basis: torch.Tensor | None = None, sh_start: int = 0
                         ) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Trilinear values of a channels-last ``volume`` [B, X, Y, Z, C] at world ``points`` [B, M, 3]
    → [B, M, C], and with ``with_grad`` channel 0's analytic gradient ∇_p [B, M, 3] (world units).
    With ``basis`` the SH block comes out as colour logits (:func:`contract_sh`), inside the fused
    kernel so that the per-sample coefficients are never stored.

    Same conventions and values as :func:`sample_volume` and :func:`sample_sdf_with_grad`
    (tests/test_kernels.py). Gradients flow into ``volume`` only: the points are treated as
    constants (the renderer's samples are).
    """
    points, bounds = points.detach(), bounds.detach()
    if basis is not None:
        basis = basis.detach()
        if basis.dim() != 3 or points.shape[1] % basis.shape[1] or sh_start + 3 * basis.shape[2] > volume.shape[-1]:
            raise ValueError(f"basis {tuple(basis.shape)} must be [B, R, n] with points {tuple(points.shape)} = "
                             f"R · S per sample and 3·n SH channels from sh_start={sh_start} in {volume.shape[-1]}")
    if kernels.use_kernels(volume, points, bounds, basis):
        from spa_lite.kernels.functions import trilinear

        return trilinear(volume, points, bounds, with_grad, basis, sh_start)
    values, grad = _corner_gather(volume, points, bounds, with_grad)
    return (values if basis is None else contract_sh(values, basis, sh_start)), grad


__all__ = ["normalize_points", "sample_volume", "sample_sdf_with_grad", "sample_channels_last", "contract_sh"]
