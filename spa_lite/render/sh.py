"""Real spherical harmonics and SH colour (paper Sec. 2.3: c = Sigmoid(Σ_l Σ_m k_l^m Y_l^m(d))).

The basis is the standard real, orthonormal SH on the unit sphere with the constants used by
PlenOctrees / Plenoxels / NeRF-SH (``eval_sh``), including their sign convention, for
``l_max`` in 0..3. Coefficient layout: the last dimension holds ``3 * (l_max + 1)**2`` numbers
as ``[R (all basis functions), G (...), B (...)]``, i.e. it reshapes to ``[..., 3, n_basis]``.

``color_mode="sh"`` (paper) evaluates the basis along the view direction, so colour is
view-dependent. ``color_mode="view_independent"`` reproduces the public reference code, which
sums the raw coefficients of each colour channel without the basis (so colour ignores the view).
"""
from __future__ import annotations

from typing import Literal

import torch

from spa_lite.utils.validate import check_choice, check_range

C0 = 0.28209479177387814
C1 = 0.4886025119029199
C2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792, 0.5462742152960396)
C3 = (-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154,
      -0.4570457994644658, 1.445305721320277, -0.5900435899266435)
MAX_DEGREE = 3

ColorMode = Literal["sh", "view_independent"]


def num_sh_basis(l_max: int) -> int:
    return (l_max + 1) ** 2


def sh_basis(directions: torch.Tensor, l_max: int) -> torch.Tensor:
    """Real SH basis Y_k(d) for unit ``directions`` [..., 3] → [..., (l_max + 1)**2]."""
    check_range("l_max", l_max, 0, MAX_DEGREE, integer=True)
    x, y, z = directions.unbind(-1)
    out = [torch.full_like(x, C0)]
    if l_max >= 1:
        out += [-C1 * y, C1 * z, -C1 * x]
    if l_max >= 2:
        xx, yy, zz, xy, yz, xz = x * x, y * y, z * z, x * y, y * z, x * z
        out += [C2[0] * xy, C2[1] * yz, C2[2] * (2 * zz - xx - yy), C2[3] * xz, C2[4] * (xx - yy)]
    if l_max >= 3:
        out += [C3[0] * y * (3 * xx - yy), C3[1] * xy * z, C3[2] * y * (4 * zz - xx - yy),
                C3[3] * z * (2 * zz - 3 * xx - 3 * yy), C3[4] * x * (4 * zz - xx - yy),
                C3[5] * z * (xx - yy), C3[6] * x * (xx - 3 * yy)]
    return torch.stack(out, dim=-1)


def sh_color(coeffs: torch.Tensor, directions: torch.Tensor, l_max: int,
             color_mode: ColorMode = "sh") -> torch.Tensor:
    """Colour in [0, 1] from SH ``coeffs`` [..., 3 * n_basis] viewed along ``directions`` [..., 3] → [..., 3]."""
    check_choice("color_mode", color_mode, ["sh", "view_independent"])
    n = num_sh_basis(l_max)
    if coeffs.shape[-1] != 3 * n:
        raise ValueError(f"coeffs last dim {coeffs.shape[-1]} != 3 * (l_max + 1)**2 = {3 * n} for l_max={l_max}")
    k = coeffs.reshape(*coeffs.shape[:-1], 3, n)  # [..., 3, n]
    if color_mode == "view_independent":
        return torch.sigmoid(k.sum(-1))
    y = sh_basis(directions, l_max)  # [..., n]
    return torch.sigmoid((k * y[..., None, :]).sum(-1))


def sh_color_rays(coeffs: torch.Tensor, directions: torch.Tensor, l_max: int,
                  color_mode: ColorMode = "sh") -> torch.Tensor:
    """:func:`sh_color` for the samples of each ray: ``coeffs`` [B, R, S, 3 * n_basis] seen along the
    rays' ``directions`` [B, R, 3] → [B, R, S, 3]. The basis is evaluated once per ray, not per sample."""
    check_choice("color_mode", color_mode, ["sh", "view_independent"])
    n = num_sh_basis(l_max)
    if coeffs.shape[-1] != 3 * n:
        raise ValueError(f"coeffs last dim {coeffs.shape[-1]} != 3 * (l_max + 1)**2 = {3 * n} for l_max={l_max}")
    k = coeffs.reshape(*coeffs.shape[:-1], 3, n)  # [B, R, S, 3, n]
    if color_mode == "view_independent":
        return torch.sigmoid(k.sum(-1))
    y = sh_basis(directions, l_max)[:, :, None, None, :]  # [B, R, 1, 1, n]
    return torch.sigmoid((k * y).sum(-1))


__all__ = ["sh_basis", "sh_color", "sh_color_rays", "num_sh_basis", "ColorMode", "C0", "MAX_DEGREE"]
