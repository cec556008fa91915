"""Relative-pose targets and pose errors for the camera-pose probe (paper Appendix F).

Conventions (written once, here):
- Poses are camera-to-world 4x4 matrices with OpenCV camera axes (x right, y down,
  z forward), as in the data contract (`spa_lite.data`).
- The relative pose of view b in view a's frame is ``T_ab = inv(cam2world_a) @ cam2world_b``,
  so ``cam2world_b = cam2world_a @ T_ab`` (what the tests check).
- Quaternions are ``(w, x, y, z)``, unit norm, sign fixed to the hemisphere ``w > 0``.
  Ties (``|w| <= eps``, a 180° turn) are broken by making the first of ``x, y, z`` whose
  magnitude exceeds ``eps`` positive. The probe's 7-D target is ``(t / scale, q)``.
- Translation normalisation: ``t / scale`` with one dataset-level ``scale`` in metres,
  by default the mean ‖t_ab‖ over the *training* pairs (so normalised translations have
  mean norm 1 and errors are comparable between datasets of different size); the same
  scale is applied to the held-out pairs. ``pose_from_target(target, scale)`` undoes it.
- Rotation error: geodesic ``θ = 2·arccos(|q1·q2|)`` (Appendix F, Eq. in "Camera Pose
  Estimation Details"), with the dot product clamped to [0, 1] and computed in float64.
"""
from __future__ import annotations

import math

import numpy as np
import torch
from scipy.spatial.transform import Rotation

QUAT_EPS = 1e-7  # |w| at or below this counts as a tie (180° rotation) in sign fixing


def relative_pose(cam2world_a: torch.Tensor, cam2world_b: torch.Tensor) -> torch.Tensor:
    """Pose of camera b in camera a's frame: ``inv(T_a) @ T_b``. [..., 4, 4] → [..., 4, 4]."""
    if cam2world_a.shape[-2:] != (4, 4) or cam2world_b.shape[-2:] != (4, 4):
        raise ValueError(f"poses must be [..., 4, 4], got {tuple(cam2world_a.shape)} and {tuple(cam2world_b.shape)}")
    return rigid_inverse(cam2world_a) @ cam2world_b


def rigid_inverse(pose: torch.Tensor) -> torch.Tensor:
    """Inverse of a rigid transform [..., 4, 4] (R^T, -R^T t); exact for rotations."""
    r = pose[..., :3, :3]
    t = pose[..., :3, 3:]
    rt = r.transpose(-1, -2)
    out = torch.zeros_like(pose)
    out[..., :3, :3] = rt
    out[..., :3, 3:] = -rt @ t
    out[..., 3, 3] = 1.0
    return out


def canonical_quaternion(q: torch.Tensor, eps: float = QUAT_EPS) -> torch.Tensor:
    """Normalise [..., 4] (w, x, y, z) quaternions and fix the sign to ``w > 0`` (ties: see module doc)."""
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    sign = torch.sign(q[..., 0])
    # Tie (|w| <= eps): the first of x, y, z with magnitude > eps decides.
    tie = q[..., 0].abs() <= eps
    tie_sign = torch.ones_like(sign)
    decided = torch.zeros_like(tie)
    for i in (1, 2, 3):
        big = (q[..., i].abs() > eps) & ~decided
        tie_sign = torch.where(big, torch.sign(q[..., i]), tie_sign)
        decided = decided | big
    sign = torch.where(tie, tie_sign, sign)
    return q * sign[..., None]


def _via_scipy(x: torch.Tensor, event: tuple[int, ...], fn) -> torch.Tensor:
    """Apply ``fn`` (numpy float64 [N, *event] → [N, *out]) over the leading dims of ``x``."""
    lead = x.shape[:x.dim() - len(event)]
    flat = x.detach().cpu().double().reshape(-1, *event).numpy()
    out = fn(flat) if flat.shape[0] else fn(_IDENTITY[event][None])[:0]  # scipy refuses empty input
    return torch.from_numpy(np.ascontiguousarray(out)).to(dtype=x.dtype, device=x.device).reshape(*lead, *out.shape[1:])


_IDENTITY = {(3, 3): np.eye(3), (4,): np.array([1.0, 0.0, 0.0, 0.0])}


def matrix_to_quaternion(rot: torch.Tensor) -> torch.Tensor:
    """Rotation matrices [..., 3, 3] → canonical unit quaternions [..., 4] (w, x, y, z).

    By scipy's ``Rotation`` (float64; a matrix that is not exactly orthogonal is projected to the
    nearest rotation), then :func:`canonical_quaternion`. Not differentiable: pose targets are data.
    """
    if rot.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrices must be [..., 3, 3], got {tuple(rot.shape)}")
    q = _via_scipy(rot, (3, 3), lambda m: Rotation.from_matrix(m).as_quat(scalar_first=True))
    return canonical_quaternion(q)


def quaternion_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Quaternions [..., 4] (w, x, y, z; normalised here) → rotation matrices [..., 3, 3] (scipy)."""
    if q.shape[-1:] != (4,):
        raise ValueError(f"quaternions must be [..., 4] (w, x, y, z), got {tuple(q.shape)}")
    return _via_scipy(q, (4,), lambda v: Rotation.from_quat(v, scalar_first=True).as_matrix())


def pose_target(cam2world_a: torch.Tensor, cam2world_b: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
    """The probe's 7-D target [..., 7] = (t_ab / scale, q_ab) for pairs of poses [..., 4, 4]."""
    if not scale > 0:
        raise ValueError(f"scale={scale!r} must be > 0 (metres per normalised translation unit)")
    rel = relative_pose(cam2world_a, cam2world_b)
    return torch.cat([rel[..., :3, 3] / scale, matrix_to_quaternion(rel[..., :3, :3])], dim=-1)


def pose_from_target(target: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
    """Invert :func:`pose_target`: [..., 7] → relative pose [..., 4, 4] in metres."""
    out = torch.zeros(*target.shape[:-1], 4, 4, dtype=target.dtype, device=target.device)
    out[..., :3, :3] = quaternion_to_matrix(target[..., 3:])
    out[..., :3, 3] = target[..., :3] * scale
    out[..., 3, 3] = 1.0
    return out


def translation_scale(cam2world_a: torch.Tensor, cam2world_b: torch.Tensor) -> float:
    """Mean ‖t_ab‖ (metres) over pairs [P, 4, 4]: the default translation normaliser."""
    t = relative_pose(cam2world_a, cam2world_b)[..., :3, 3]
    s = float(t.norm(dim=-1).mean())
    if not math.isfinite(s) or s <= 0:
        raise ValueError(f"translation scale={s} is not positive: do the paired views have distinct positions?")
    return s


def geodesic_error(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Geodesic angle (rad) between rotations given as quaternions [..., 4]: 2·arccos(|q1·q2|).

    Both are normalised first (a probe's raw output is not unit); q and −q give 0.
    """
    a = q1.double() / q1.double().norm(dim=-1, keepdim=True).clamp_min(1e-12)
    b = q2.double() / q2.double().norm(dim=-1, keepdim=True).clamp_min(1e-12)
    dot = (a * b).sum(-1).abs().clamp(0.0, 1.0)
    return (2.0 * torch.arccos(dot)).to(q1.dtype)


def translation_error(t1: torch.Tensor, t2: torch.Tensor) -> torch.Tensor:
    """Euclidean distance between translations [..., 3] (Appendix F)."""
    return (t1 - t2).norm(dim=-1)


def rotation_angle(q: torch.Tensor) -> torch.Tensor:
    """Rotation angle (rad, in [0, π]) of quaternions [..., 4]: the geodesic distance to identity."""
    ident = torch.zeros_like(q)
    ident[..., 0] = 1.0
    return geodesic_error(q, ident)


__all__ = ["relative_pose", "rigid_inverse", "canonical_quaternion", "matrix_to_quaternion",
           "quaternion_to_matrix", "pose_target", "pose_from_target", "translation_scale",
           "geodesic_error", "translation_error", "rotation_angle", "QUAT_EPS"]
