"""Surface geometry of a z-depth map, in torch: camera / world points and surface normals.

One home for the targets the supervised positive controls train on (:mod:`spa_lite.model.supervised`)
and the dense probes score (:mod:`spa_lite.probe.dense`). Conventions are the data's: OpenCV cameras
(x right, y down, z forward), pixel centres at (j + 0.5, i + 0.5), z-depth in metres, 0 = no surface.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F


def camera_points(depth: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Camera-frame points [..., H, W, 3] of z-depth maps [..., H, W] with intrinsics [..., 3, 3]."""
    h, w = depth.shape[-2:]
    i, j = torch.meshgrid(torch.arange(h, device=depth.device, dtype=depth.dtype) + 0.5,
                          torch.arange(w, device=depth.device, dtype=depth.dtype) + 0.5, indexing="ij")
    pix = torch.stack([j, i, torch.ones_like(j)], dim=-1)  # [H, W, 3]
    kinv = torch.linalg.inv(K.to(depth.dtype))  # [..., 3, 3]
    rays = torch.einsum("...ab,hwb->...hwa", kinv, pix)  # [..., H, W, 3], z = 1
    return rays * depth[..., None]


def world_points(depth: torch.Tensor, K: torch.Tensor, cam2world: torch.Tensor) -> torch.Tensor:
    """World-frame points [..., H, W, 3] of z-depth maps (invalid pixels give the camera centre)."""
    pc = camera_points(depth, K)
    c2w = cam2world.to(depth.dtype)
    return torch.einsum("...ab,...hwb->...hwa", c2w[..., :3, :3], pc) + c2w[..., None, None, :3, 3]


def normals_from_depth(depth: torch.Tensor, K: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Camera-frame unit normals [..., H, W, 3] facing the camera, and their validity [..., H, W] (bool).

    Central differences of the camera points; a pixel is valid when it and its four neighbours
    hit a surface and the two tangents are not parallel. Border pixels are invalid.
    """
    p = camera_points(depth, K)
    valid = depth > 0
    dx = p[..., 1:-1, 2:, :] - p[..., 1:-1, :-2, :]
    dy = p[..., 2:, 1:-1, :] - p[..., :-2, 1:-1, :]
    n = torch.cross(dy, dx, dim=-1)  # x right, y down, z forward: dy × dx points towards the camera (−z)
    norm = n.norm(dim=-1)
    ok = (valid[..., 1:-1, 1:-1] & valid[..., 1:-1, 2:] & valid[..., 1:-1, :-2] & valid[..., 2:, 1:-1]
          & valid[..., :-2, 1:-1] & (norm > 1e-12))
    n = n / norm.clamp_min(1e-12)[..., None]
    out = F.pad(n.movedim(-1, -3), (1, 1, 1, 1)).movedim(-3, -1)  # zero normals on the border
    ok = F.pad(ok, (1, 1, 1, 1), value=False)
    return out, ok


def angular_error_deg(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Angle in degrees between normal fields [..., 3] (pred is normalised first)."""
    pred = pred / pred.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    cos = (pred * target).sum(-1).clamp(-1.0, 1.0)
    return torch.rad2deg(torch.acos(cos))


__all__ = ["camera_points", "world_points", "normals_from_depth", "angular_error_deg"]
