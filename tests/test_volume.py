"""Feature volume: scene bounds, voxel projection, deformable attention over views, unseen voxels, upsampler."""
import math

import numpy as np
import pytest
import torch

from spa_lite.data.cameras import intrinsics, look_at, project
from spa_lite.model.deform_attn import MultiViewDeformableAttention
from spa_lite.model.upsample import FeatureUpsampler, upsample_factors
from spa_lite.model.volume import (FeatureVolume, backproject_depth, camera_bounds, depth_statistics, project_points,
                                   scene_bounds, voxel_centers)


def views(size=32):
    eyes = [(2.0, 0.0, 1.0), (0.0, 2.5, 0.5), (-1.5, -1.5, 1.5)]
    K = np.stack([intrinsics(60.0, size)] * 3)
    c2w = np.stack([look_at(e, (0.0, 0.0, 0.2)) for e in eyes])
    return torch.tensor(K, dtype=torch.float32)[None], torch.tensor(c2w, dtype=torch.float32)[None]


def test_a_voxel_at_a_known_point_lands_at_the_expected_pixel_in_each_view():
    K, c2w = views()
    p = np.array([0.1, -0.2, 0.3])
    size = np.array([0.05, 0.1, 0.2])
    idx = np.array([3, 1, 2])  # grid 4×4×4; voxel (3, 1, 2) centred at p
    lo = p - (idx + 0.5) * size
    bounds = torch.tensor(np.stack([lo, lo + 4 * size]), dtype=torch.float32)[None]
    centres = voxel_centers(bounds, (4, 4, 4))
    flat = (3 * 4 + 1) * 4 + 2
    assert torch.allclose(centres[0, flat], torch.tensor(p, dtype=torch.float32), atol=1e-6)
    uv, z, vis = project_points(centres, K, c2w, 32, 32)
    for v in range(3):
        exp_uv, exp_z = project(p[None], K[0, v].double().numpy(), c2w[0, v].double().numpy())
        assert np.allclose(uv[0, v, flat].numpy(), exp_uv[0], atol=1e-3) and abs(z[0, v, flat].item() - exp_z[0]) < 1e-4
        assert vis[0, v, flat]


def test_visibility_excludes_points_behind_or_outside_the_image():
    K, c2w = views()
    eye = c2w[0, 0, :3, 3]
    fwd = c2w[0, 0, :3, 2]
    right = c2w[0, 0, :3, 0]
    pts = torch.stack([eye + fwd, eye - fwd, eye + fwd + 5 * right])[None]  # centre, behind, far right
    uv, z, vis = project_points(pts, K[:, :1], c2w[:, :1], 32, 32)
    assert vis[0, 0].tolist() == [True, False, False]
    assert torch.allclose(uv[0, 0, 0], torch.tensor([16.0, 16.0]), atol=1e-4)  # optical axis hits W/2


def test_scene_bounds_cover_the_depth_points_and_ignore_outliers():
    K, c2w = views(size=32)
    g = torch.Generator().manual_seed(0)
    depth = 2.0 + 0.1 * torch.rand(1, 3, 32, 32, generator=g)
    depth[0, 0, 0, :3] = 100.0  # a few stray readings
    depth[0, 1, :4] = 0.0  # invalid pixels
    all_pts = backproject_depth(depth, K, c2w).reshape(-1, 3)  # [V*H*W, 3]
    flat = depth.reshape(-1)
    pts, inlier = all_pts[flat > 0], all_pts[(flat > 0) & (flat < 50)]
    bounds = scene_bounds(depth, K, c2w, percentile=1.0, margin=0.1)[0]
    inside = ((inlier >= bounds[0]) & (inlier <= bounds[1])).all(-1).float().mean()
    assert inside > 0.95
    assert (bounds[1] - bounds[0]).max() < 2 * (inlier.max(0).values - inlier.min(0).values).max()
    assert pts.abs().max() > 50  # the outliers were there ...
    assert bounds.abs().max() < 10  # ... and did not blow the box up
    empty = scene_bounds(torch.zeros(1, 3, 32, 32), K, c2w)  # no valid depth: 2 m cube around the cameras
    assert torch.allclose(empty[0, 1] - empty[0, 0], torch.full((3,), 2.0))


@pytest.mark.parametrize("key_from_values", [False, True])
def test_deformable_attention_unseen_voxels_and_invisible_views(key_from_values):
    torch.manual_seed(0)
    attn = MultiViewDeformableAttention(dim=16, value_dim=8, num_heads=4, num_points=3, key_from_values=key_from_values)
    with torch.no_grad():  # non-trivial logits so that the softmax matters
        attn.attention_logits.weight.normal_(0, 0.5)
    q = torch.randn(1, 5, 16)
    uv = torch.rand(1, 2, 5, 2) * 8
    vis = torch.tensor([[[True, True, False, False, True], [True, False, True, False, False]]])
    maps = torch.randn(1, 2, 8, 8, 8)
    out, seen = attn(q, uv, vis, maps)
    assert seen[0].tolist() == [True, True, True, False, True] and torch.isfinite(out).all()
    empty = attn.output_proj(attn.empty)
    assert torch.allclose(out[0, 3], empty, atol=1e-6)  # the learned empty feature, explicitly
    maps2 = maps.clone()
    maps2[:, 1] = torch.randn(8, 8, 8)  # change view 1 only
    out2, _ = attn(q, uv, vis, maps2)
    assert torch.allclose(out2[0, [1, 4]], out[0, [1, 4]], atol=1e-6)  # voxels view 1 does not see
    assert not torch.allclose(out2[0, [0, 2]], out[0, [0, 2]], atol=1e-4)  # voxels it sees
    # ring initialisation: head h points along 2πh/heads, point p at radius p + 1 (max-norm)
    ring = attn.sampling_offsets.bias.reshape(4, 3, 2)
    assert torch.allclose(ring[0], torch.tensor([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]))
    assert torch.allclose(ring[1, 2], torch.tensor([0.0, 3.0]), atol=1e-6)


def test_feature_volume_shapes_and_gradients():
    K, c2w = views(size=16)
    vol = FeatureVolume((6, 5, 4), dim=8, feature_dim=6, num_heads=2, num_points=2)
    maps = torch.randn(1, 3, 6, 16, 16, requires_grad=True)
    bounds = torch.tensor([[[-0.5, -0.5, 0.0], [0.5, 0.5, 0.6]]])
    out, info = vol(maps, K, c2w, bounds)
    assert out.shape == (1, 8, 6, 5, 4) and info["seen"].shape == (1, 120) and info["seen"].all()
    out.square().mean().backward()
    assert maps.grad.abs().sum() > 0 and vol.query.grad.abs().sum() > 0


def test_upsampler_factors_and_shapes():
    assert upsample_factors(16) == (4, 4) and upsample_factors(8) == (4, 2) and upsample_factors(9) == (3, 3)
    assert upsample_factors(7) == (7, 1) and upsample_factors(1) == (1, 1)
    up = FeatureUpsampler(in_dim=12, out_dim=5, patch_size=8)
    y = up(torch.randn(2, 12, 3, 4))
    assert y.shape == (2, 5, 24, 32) and y.is_contiguous()
    with pytest.raises(ValueError, match="multiply"):
        FeatureUpsampler(12, 5, 8, factors=(3, 3))
    assert math.prod(FeatureUpsampler(12, 5, 16).factors) == 16


def test_camera_box_contains_every_frustum_between_its_depths_and_uses_no_depth_map():
    K, c2w = views()
    near, far = torch.tensor([0.5]), torch.tensor([3.0])
    box = camera_bounds(K, c2w, 32, 32, near, far)[0]  # [2, 3]
    # random pixels of every view at random depths in [near, far] lie inside the box
    g = torch.Generator().manual_seed(0)
    for v in range(3):
        uv = torch.rand(200, 2, generator=g) * 32
        z = near + (far - near) * torch.rand(200, 1, generator=g)
        cam = torch.cat([uv, torch.ones(200, 1)], -1) @ torch.linalg.inv(K[0, v]).T * z
        world = cam @ c2w[0, v, :3, :3].T + c2w[0, v, :3, 3]
        assert ((world >= box[0] - 1e-5) & (world <= box[1] + 1e-5)).all()
    # the box is tight: its faces are touched by frustum corners (no margin)
    corners = torch.tensor([[0.0, 0, 1], [32, 0, 1], [0, 32, 1], [32, 32, 1]]) @ torch.linalg.inv(K[0]).transpose(-1, -2)
    pts = torch.cat([corners * 0.5, corners * 3.0], 1) @ c2w[0, :, :3, :3].transpose(-1, -2) + c2w[0, :, None, :3, 3]
    assert torch.allclose(pts.reshape(-1, 3).amin(0), box[0], atol=1e-5)
    assert torch.allclose(pts.reshape(-1, 3).amax(0), box[1], atol=1e-5)


def test_depth_statistics_per_family_from_valid_pixels_only():
    samples = [{"depth": torch.tensor([[0.0, 1.0], [2.0, 3.0]]), "family": "a"},
               {"depth": torch.tensor([[5.0, 5.0], [5.0, 0.0]]), "family": "b"}]
    stats = depth_statistics(samples, percentile=0.0 + 1e-9)
    assert stats["a"] == pytest.approx([1.0, 3.0, 2.0], abs=1e-4)  # zeros are invalid, not depths
    assert stats["b"] == pytest.approx([5.0, 5.0, 5.0])
    with pytest.raises(ValueError, match="no valid depth"):
        depth_statistics([{"depth": torch.zeros(2, 2), "family": "a"}])


def test_view_variance_is_zero_where_views_agree_and_ignores_views_that_do_not_see():
    from spa_lite.model.volume import ViewVariance

    torch.manual_seed(0)
    vv = ViewVariance(feature_dim=3, dim=4, stat_dim=3)
    with torch.no_grad():  # identity statistics, so the output is readable
        vv.proj_in.weight.copy_(torch.eye(3)[:, :, None, None])
        vv.proj_in.bias.zero_()
        vv.proj_out.weight.zero_()
        vv.proj_out.weight[:4, :4] = torch.eye(4)
    maps = torch.zeros(1, 3, 3, 4, 4)
    maps[0, 0, :, :, :2] = 1.0  # view 0: left half 1, right half 0
    maps[0, 1] = 1.0  # view 1: all 1
    maps[0, 2] = 5.0  # view 2: all 5, but it will not see the points
    uv = torch.tensor([[1.0, 2.0], [3.0, 2.0]]).expand(1, 3, 2, 2).clone()  # point 0 on the left, point 1 right
    visible = torch.tensor([[[True, True], [True, True], [False, False]]])
    out = vv(maps, uv, visible)[0]  # [M, dim]
    assert torch.allclose(out[0, :3], torch.zeros(3), atol=1e-6)  # views 0 and 1 agree (1 and 1)
    assert torch.allclose(out[1, :3], torch.full((3,), 0.25), atol=1e-6)  # 0 and 1 differ: variance 0.25
    assert torch.allclose(out[:, 3], torch.full((2,), 2 / 3))  # two of three views see each point
    fresh = ViewVariance(3, 4)
    assert fresh(maps, uv, visible).abs().max() == 0  # zero-initialised: a no-op at step 0


def test_feature_volume_with_view_variance_has_gradients_to_the_maps():
    K, c2w = views(16)
    maps = torch.randn(1, 3, 8, 16, 16, requires_grad=True)
    vol = FeatureVolume((4, 4, 4), 8, 8, 2, 2, view_variance=True)
    with torch.no_grad():
        vol.variance.proj_out.weight.normal_()
    bounds = torch.tensor([[[-0.5, -0.5, -0.3], [0.5, 0.5, 0.7]]])
    out, info = vol(maps, K, c2w, bounds)
    out.sum().backward()
    assert out.shape == (1, 8, 4, 4, 4) and maps.grad.abs().sum() > 0
    assert vol.variance.proj_in.weight.grad.abs().sum() > 0
