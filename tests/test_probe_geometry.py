"""Relative-pose targets, quaternions and pose errors (paper Appendix F)."""
import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from spa_lite.probe.geometry import (canonical_quaternion, geodesic_error, matrix_to_quaternion, pose_from_target,
                                     pose_target, quaternion_to_matrix, relative_pose, rotation_angle,
                                     translation_error, translation_scale, QUAT_EPS)


def random_poses(n, seed=0):
    rng = np.random.default_rng(seed)
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    poses[:, :3, 3] = rng.normal(size=(n, 3)) * 2.0
    return torch.tensor(poses)


def to_wxyz(q_xyzw):
    return torch.tensor(np.concatenate([q_xyzw[..., 3:], q_xyzw[..., :3]], -1))


def test_geodesic_zero_for_equal_and_opposite_quaternions():
    q = canonical_quaternion(torch.randn(100, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(0)))
    assert geodesic_error(q, q).abs().max() < 1e-7
    assert geodesic_error(q, -q).abs().max() < 1e-7
    q32 = q.float()
    assert geodesic_error(q32, q32).abs().max() < 1e-6  # computed in float64 inside, no arccos(1-ε) blow-up


def test_geodesic_is_half_pi_for_a_90_degree_turn():
    ident = torch.tensor([1.0, 0.0, 0.0, 0.0])
    for axis in range(3):
        q = torch.zeros(4)
        q[0] = math.cos(math.pi / 4)
        q[1 + axis] = math.sin(math.pi / 4)
        assert geodesic_error(ident, q).item() == pytest.approx(math.pi / 2, abs=1e-6)
        assert geodesic_error(q, -ident).item() == pytest.approx(math.pi / 2, abs=1e-6)


def test_geodesic_matches_scipy_on_random_rotations():
    r1, r2 = Rotation.random(200, random_state=1), Rotation.random(200, random_state=2)
    expected = (r1.inv() * r2).magnitude()
    got = geodesic_error(to_wxyz(r1.as_quat()), to_wxyz(r2.as_quat())).numpy()
    np.testing.assert_allclose(got, expected, atol=1e-7)
    # unnormalised inputs (a probe's raw output) give the same angle
    got2 = geodesic_error(3.0 * to_wxyz(r1.as_quat()), 0.5 * to_wxyz(r2.as_quat())).numpy()
    np.testing.assert_allclose(got2, expected, atol=1e-7)


def test_matrix_to_quaternion_matches_scipy_and_round_trips():
    r = Rotation.random(500, random_state=3)
    # include near-180° rotations, where the naive w-pivot formula breaks down
    extra = Rotation.from_rotvec(np.array([[math.pi - 1e-4, 0, 0], [0, math.pi, 0], [0.3, -0.5, 0.0]]) *
                                 np.array([[1.0], [1.0], [math.pi / np.linalg.norm([0.3, -0.5])]]))
    r = Rotation.concatenate([r, extra])
    mats = torch.tensor(r.as_matrix())
    q = matrix_to_quaternion(mats)
    assert (q[:, 0] >= -QUAT_EPS).all(), "sign must be fixed to the w >= 0 hemisphere (ties within eps)"
    assert (q[-2:, 0].abs() < 1e-9).all()  # the two half turns really are ties
    np.testing.assert_allclose(q.norm(dim=-1).numpy(), 1.0, atol=1e-12)
    ref = to_wxyz(r.as_quat())
    assert geodesic_error(q, ref).max() < 1e-6
    np.testing.assert_allclose(quaternion_to_matrix(q).numpy(), r.as_matrix(), atol=1e-9)


def test_quaternion_convention_hand_computed():
    # (w, x, y, z) = (cos 45°, 0, 0, sin 45°): +90° about z, an active rotation taking x to y.
    h = math.sqrt(0.5)
    rz = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    np.testing.assert_allclose(quaternion_to_matrix(torch.tensor([h, 0.0, 0.0, h], dtype=torch.float64)).numpy(),
                               rz.numpy(), atol=1e-12)
    np.testing.assert_allclose(matrix_to_quaternion(rz).numpy(), [h, 0.0, 0.0, h], atol=1e-12)
    # +90° about x takes y to z; a scalar-last mix-up or a transposed (passive) matrix fails this.
    rx = quaternion_to_matrix(torch.tensor([h, h, 0.0, 0.0], dtype=torch.float64))
    np.testing.assert_allclose((rx @ torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)).numpy(), [0, 0, 1], atol=1e-12)
    # shapes, dtype and empty batches are kept; an unnormalised quaternion gives the same matrix
    q = torch.tensor([[2 * h, 0.0, 0.0, 2 * h]] * 6, dtype=torch.float32).reshape(2, 3, 4)
    m = quaternion_to_matrix(q)
    assert m.shape == (2, 3, 3, 3) and m.dtype == torch.float32
    assert matrix_to_quaternion(torch.zeros(0, 3, 3)).shape == (0, 4)
    with pytest.raises(ValueError, match=r"\[\.\.\., 4\]"):
        quaternion_to_matrix(torch.zeros(3))


def test_canonical_quaternion_tie_break_for_half_turns():
    q = torch.tensor([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -0.6, 0.8], [-0.0, 0.0, 0.0, -1.0]])
    c = canonical_quaternion(q)
    assert torch.allclose(c, torch.tensor([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.6, -0.8], [0.0, 0.0, 0.0, 1.0]]))
    # q and -q map to the same canonical quaternion
    assert torch.allclose(canonical_quaternion(-q), c)


def test_translation_error_hand_computed():
    t1 = torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])
    t2 = torch.tensor([[4.0, 6.0, 3.0], [1.0, 1.0, 1.0]])
    np.testing.assert_allclose(translation_error(t1, t2).numpy(), [5.0, math.sqrt(3.0)], rtol=1e-6)


def test_composing_first_pose_with_target_gives_second_pose():
    a, b = random_poses(64, seed=4), random_poses(64, seed=5)
    scale = translation_scale(a, b)
    target = pose_target(a, b, scale)  # [64, 7], translation normalised
    assert target.shape == (64, 7)
    assert (target[:, 3] >= 0).all()
    # normalised translations have mean norm 1 with the default normaliser
    assert target[:, :3].norm(dim=-1).mean().item() == pytest.approx(1.0, abs=1e-9)
    recon = a @ pose_from_target(target, scale)
    np.testing.assert_allclose(recon.numpy(), b.numpy(), atol=1e-9)
    # forgetting to undo the normalisation does not give the second pose
    assert not torch.allclose(a @ pose_from_target(target, 1.0), b, atol=1e-3)


def test_relative_pose_of_a_known_motion():
    a = torch.eye(4, dtype=torch.float64)
    a[:3, 3] = torch.tensor([1.0, 0.0, 0.0])
    b = torch.eye(4, dtype=torch.float64)
    b[:3, :3] = torch.tensor(Rotation.from_euler("z", 90, degrees=True).as_matrix())
    b[:3, 3] = torch.tensor([1.0, 2.0, 0.0])
    rel = relative_pose(a, b)
    np.testing.assert_allclose(rel[:3, 3].numpy(), [0.0, 2.0, 0.0], atol=1e-12)
    q = pose_target(a, b)[3:]
    assert rotation_angle(q).item() == pytest.approx(math.pi / 2, abs=1e-9)


def test_bad_scale_is_rejected():
    a = random_poses(2)
    with pytest.raises(ValueError, match="scale"):
        pose_target(a, a, scale=0.0)
    with pytest.raises(ValueError, match="scale"):
        translation_scale(a, a)  # identical cameras: no translation to normalise by
