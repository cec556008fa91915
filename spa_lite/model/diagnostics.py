"""Geometry diagnostics of one SPA training render: is the field a distance field, does the render
weight sit on the surface, how much of the colour comes from the view direction?

Logged every step as ``diag/<name>`` (``metrics.csv``), all without gradients. With b = D − t the
ground-truth ray depth minus a sample's distance (working frame) and t_band the SDF band half-width
(``sdf_threshold`` or ``sdf_threshold_voxels`` × voxel), samples of rays with valid depth are:
near (|b| ≤ t_band), free (b > t_band, in front of the surface) or behind (b < −t_band).

- ``eik_near`` / ``eik_free`` / ``eik_behind``: mean (‖∇s‖ − 1)² per region (the eikonal term
  as a whole mixes them; behind surfaces nothing but the eikonal term constrains s);
- ``grad_norm_band``: median ‖∇s‖ in the band (1 for a distance field);
- ``weight_surface`` / ``weight_free`` / ``weight_behind``: share of the render weight Σw on
  interval midpoints within ±1 voxel of the true surface, in front of it, behind it (a NeuS field
  that learned the surface puts most weight within a voxel of it);
- ``logit_std_dc`` / ``logit_std_view`` and ``view_share`` = std_view / (std_dc + std_view): the
  spread over rays of the colour logit's DC part (k_0 Y_0) and of its view-dependent part
  (Σ_{l≥1} k_l Y_l(d)), sampled at each ray's rendered surface point — a scene-independent
  "colour from the view direction" shortcut shows as a large view share.
"""
from __future__ import annotations

import torch

from spa_lite.render.grid import sample_volume
from spa_lite.render.sh import num_sh_basis, sh_basis


def voxel_edge(box: torch.Tensor, grid: tuple[int, int, int]) -> torch.Tensor:
    """Geometric-mean voxel edge [B] of boxes [B, 2, 3] split into ``grid`` voxels."""
    size = (box[:, 1] - box[:, 0]) / torch.tensor(grid, device=box.device, dtype=box.dtype)
    return size.prod(-1) ** (1.0 / 3.0)


def _mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return x[mask].mean() if mask.any() else torch.tensor(float("nan"), device=x.device)


@torch.no_grad()
def geometry_diagnostics(render: dict, depth: torch.Tensor, valid: torch.Tensor, band: torch.Tensor | float,
                         voxel: torch.Tensor) -> dict[str, torch.Tensor]:
    """Field and weight diagnostics (module doc). ``depth``/``valid`` [B, R]; ``band`` the band
    half-width (float or [B, 1, 1]); ``voxel`` [B] (working frame)."""
    out: dict[str, torch.Tensor] = {}
    t = render["t"]  # [B, R, S]
    b = depth[..., None] - t
    v = valid[..., None].expand_as(b)
    near, free, behind = v & (b.abs() <= band), v & (b > band), v & (b < -band)
    if render.get("sdf_grad") is not None:
        gn = render["sdf_grad"].norm(dim=-1)
        err = (gn - 1.0) ** 2
        out["diag/eik_near"], out["diag/eik_free"], out["diag/eik_behind"] = (
            _mean(err, near), _mean(err, free), _mean(err, behind))
        out["diag/grad_norm_band"] = gn[near].median() if near.any() else torch.tensor(float("nan"))
    w = render["weights"]  # [B, R, S-1] on intervals [t_j, t_j+1]
    mid = 0.5 * (t[..., 1:] + t[..., :-1])
    bm = depth[..., None] - mid
    vox = voxel.reshape(-1, 1, 1)
    wv = w * valid[..., None]
    total = wv.sum().clamp(min=1e-12)
    out["diag/weight_surface"] = (wv * (bm.abs() <= vox)).sum() / total
    out["diag/weight_free"] = (wv * (bm > vox)).sum() / total
    out["diag/weight_behind"] = (wv * (bm < -vox)).sum() / total
    return out


@torch.no_grad()
def view_dependence(sh: torch.Tensor, box: torch.Tensor, origins: torch.Tensor, directions: torch.Tensor,
                    ray_depth: torch.Tensor, mask: torch.Tensor, l_max: int) -> dict[str, torch.Tensor]:
    """Spread of the DC and the view-dependent parts of the colour logit at the rendered surface
    points ``origins + ray_depth · directions`` [B, R, 3] of rays in ``mask`` [B, R]."""
    n = num_sh_basis(l_max)
    if n == 1 or not mask.any():
        nan = torch.tensor(float("nan"), device=sh.device)
        return {"diag/logit_std_dc": nan, "diag/logit_std_view": nan, "diag/view_share": nan}
    p = origins + ray_depth[..., None] * directions
    k = sample_volume(sh, p, box).reshape(*p.shape[:2], 3, n)  # [B, R, 3, n]
    y = sh_basis(directions, l_max)[..., None, :]  # [B, R, 1, n]
    dc = (k[..., :1] * y[..., :1]).sum(-1)[mask]  # [N, 3]
    view = (k[..., 1:] * y[..., 1:]).sum(-1)[mask]
    s_dc, s_view = dc.std(0).mean(), view.std(0).mean()
    return {"diag/logit_std_dc": s_dc, "diag/logit_std_view": s_view,
            "diag/view_share": s_view / (s_dc + s_view).clamp(min=1e-12)}


__all__ = ["voxel_edge", "geometry_diagnostics", "view_dependence"]
