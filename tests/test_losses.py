"""Losses of Sec. 2.4 / Appendix A: zero exactly at a perfect prediction, the SDF band readings, switches."""
import math

import pytest
import torch

from spa_lite.losses import (LossConfig, band_threshold, color_loss, depth_loss, eikonal_loss, sdf_losses, sdf_masks,
                             semantic_loss, spa_losses)

ALL = torch.ones(2, 5, dtype=torch.bool)


def test_rendering_losses_zero_exactly_at_perfect_prediction_positive_otherwise():
    g = torch.Generator().manual_seed(0)
    rgb = torch.rand(2, 5, 3, generator=g)
    assert color_loss(rgb, rgb, ALL) == 0 and color_loss(rgb + 0.1, rgb, ALL) > 0
    assert torch.isclose(color_loss(rgb + 0.1, rgb, ALL), torch.tensor(0.1))
    d = torch.rand(2, 5, generator=g) + 0.5
    assert depth_loss(d, d, ALL) == 0 and torch.isclose(depth_loss(d + 0.2, d, ALL), torch.tensor(0.2))
    f = torch.randn(2, 5, 8, generator=g)
    for kind in ("l1", "l2", "cosine"):
        assert semantic_loss(f, f, ALL, kind).abs() < 1e-6
        assert semantic_loss(f + torch.randn(2, 5, 8, generator=g), f, ALL, kind) > 0.01
    assert semantic_loss(2 * f, f, ALL, "cosine").abs() < 1e-6  # cosine ignores the scale ...
    assert semantic_loss(2 * f, f, ALL, "l1") > 0  # ... L1 does not
    # masked rays do not count
    mask = ALL.clone()
    mask[:, 0] = False
    bad = d.clone()
    bad[:, 0] += 5.0
    assert depth_loss(bad, d, mask) == 0 and depth_loss(bad, d, ALL) > 0


def test_eikonal_zero_for_unit_gradients():
    g = torch.nn.functional.normalize(torch.randn(2, 5, 7, 3), dim=-1)
    assert eikonal_loss(g, ALL).abs() < 1e-10
    assert torch.isclose(eikonal_loss(3 * g, ALL), torch.tensor(4.0))


def samples():
    """One ray, ground-truth depth D = 1: a point in front (b = 0.5), near the surface (b = 0.02),
    just behind (b = -0.02) and deep behind (b = -0.5)."""
    t = torch.tensor([[[0.5, 0.98, 1.02, 1.5]]])
    return t, torch.ones(1, 1), torch.ones(1, 1, dtype=torch.bool)


def test_perfect_sdf_gives_zero_sdf_and_free_loss():
    t, d, valid = samples()
    b = d[..., None] - t
    for reading in ("band", "literal"):
        l_sdf, l_free = sdf_losses(t, b.clone(), d, valid, LossConfig(free_space_reading=reading))
        assert l_sdf.abs() < 1e-7 and l_free == 0
        l_sdf, l_free = sdf_losses(t, b + 0.1, d, valid, LossConfig(free_space_reading=reading))
        assert l_sdf > 0 and l_free > 0
    # "rest" puts the deep-behind point (b = -0.5) in free space, where no SDF value is free of
    # loss: max(0, e^{-α s} - 1, s - b) = 0 needs 0 <= s <= b < 0 — the flaw of that reading
    _, l_free = sdf_losses(t, b.clone(), d, valid, LossConfig(free_space_reading="rest"))
    assert l_free > 0


def test_free_space_readings_on_hand_made_samples():
    t, d, valid = samples()
    b = (d[..., None] - t)[0, 0]
    near, free = sdf_masks(b, LossConfig(free_space_reading="band"))
    assert near.tolist() == [False, True, True, False] and free.tolist() == [True, False, False, False]
    near, free = sdf_masks(b, LossConfig(free_space_reading="literal"))  # Appendix A: b <= t, rest free
    assert near.tolist() == [False, True, True, True] and free.tolist() == [True, False, False, False]
    near, free = sdf_masks(b, LossConfig(free_space_reading="rest"))
    assert near.tolist() == [False, True, True, False] and free.tolist() == [True, False, False, True]
    near, free = sdf_masks(b, LossConfig(sdf_band="reference"))  # 0.25 truncation band
    assert near.tolist() == [False, True, True, False] and free.tolist() == [True, False, False, False]

    # a correct-looking SDF: positive in front (0.3 ≤ b), exact near the surface, -0.5 deep behind
    s = torch.tensor([[[0.3, 0.02, -0.02, -0.5]]])
    n = 4  # Appendix A averages over all N_r · N_p samples
    for reading in ("band", "literal"):
        l_sdf, l_free = sdf_losses(t, s, d, valid, LossConfig(free_space_reading=reading))
        assert l_sdf.abs() < 1e-7 and l_free == 0
    l_sdf, l_free = sdf_losses(t, s, d, valid, LossConfig(free_space_reading="rest"))
    assert l_sdf.abs() < 1e-7 and torch.isclose(l_free, torch.tensor((math.exp(2.5) - 1) / n))  # penalises s < 0 behind
    # behind the surface with a positive SDF: only the literal reading supervises it
    s2 = s.clone()
    s2[..., 3] = 0.4
    l_sdf, l_free = sdf_losses(t, s2, d, valid, LossConfig(free_space_reading="band"))
    assert l_sdf.abs() < 1e-7 and l_free == 0
    l_sdf, _ = sdf_losses(t, s2, d, valid, LossConfig(free_space_reading="literal"))
    assert torch.isclose(l_sdf, torch.tensor(0.9 / n))
    # free-space term max(0, e^{-α s} - 1, s - b) in front of the surface
    for s0, expect in ((-0.1, math.exp(0.5) - 1), (0.7, 0.7 - 0.5), (0.2, 0.0)):
        s3 = s.clone()
        s3[..., 0] = s0
        _, l_free = sdf_losses(t, s3, d, valid, LossConfig())
        assert abs(l_free.item() - expect / n) < 1e-6
    # reference: hinge relu(tr - s) in front of the 0.25 band
    ref = LossConfig(sdf_band="reference")
    _, l_free = sdf_losses(t, s, d, valid, ref)
    assert torch.isclose(l_free, torch.tensor(0.0))  # s = 0.3 ≥ tr
    s4 = s.clone()
    s4[..., 0] = 0.1
    _, l_free = sdf_losses(t, s4, d, valid, ref)
    assert torch.isclose(l_free, torch.tensor(0.15 / n))


def test_invalid_rays_get_no_sdf_supervision_and_exp_does_not_overflow():
    t, d, _ = samples()
    s = torch.full((1, 1, 4), -50.0, requires_grad=True)
    l_sdf, l_free = sdf_losses(t, s, d, torch.zeros(1, 1, dtype=torch.bool), LossConfig())
    assert l_sdf == 0 and l_free == 0
    _, l_free = sdf_losses(t, s, d, torch.ones(1, 1, dtype=torch.bool), LossConfig())
    l_free.backward()
    assert torch.isfinite(l_free) and torch.isfinite(s.grad).all() and s.grad[0, 0, 0] < 0


def test_spa_losses_total_is_the_weighted_sum_and_switches_drop_terms():
    g = torch.Generator().manual_seed(0)
    render = {"rgb": torch.rand(2, 5, 3, generator=g), "depth": torch.rand(2, 5, generator=g) + 0.5,
              "semantic": torch.randn(2, 5, 4, generator=g), "t": torch.rand(2, 5, 6, generator=g).sort(-1).values * 2,
              "sdf": torch.randn(2, 5, 6, generator=g) * 0.1, "sdf_grad": torch.randn(2, 5, 6, 3, generator=g)}
    target = {"rgb": torch.rand(2, 5, 3, generator=g), "depth": torch.rand(2, 5, generator=g) + 0.5,
              "semantic": torch.randn(2, 5, 4, generator=g), "hit": ALL, "valid": ALL}
    cfg = LossConfig()
    out = spa_losses(render, target, cfg)
    total = sum(getattr(cfg, f"lambda_{k}") * out[f"loss/{k}"] for k in
                ("color", "depth", "semantic", "eikonal", "sdf", "free"))
    assert torch.isclose(out["loss"], total)
    out = spa_losses(render, target, LossConfig(depth_loss=False, semantic_loss=False))
    assert "loss/depth" not in out and "loss/semantic" not in out and "loss/color" in out


def test_bad_loss_config_fails_with_a_clear_message():
    with pytest.raises(ValueError, match="at least one rendering loss"):
        LossConfig(color_loss=False, depth_loss=False, semantic_loss=False)
    with pytest.raises(ValueError, match="lambda_sdf"):
        LossConfig(lambda_sdf=-1.0)
    with pytest.raises(ValueError, match="free_space_reading"):
        LossConfig(free_space_reading="both")
    with pytest.raises(ValueError, match="semantic_loss_kind"):
        LossConfig(semantic_loss_kind="huber")
    with pytest.raises(ValueError, match="sdf_band"):
        LossConfig(sdf_band="wide")


def test_truncated_free_space_target_builds_a_distance_field_where_the_bound_does_not():
    t, d, valid = samples()
    b = d[..., None] - t  # [0.5, 0.02, -0.02, -0.5]
    flat = b.clone()
    flat[..., 0] = 0.03  # the measured failure: a small positive SDF far in front of the surface
    bound = LossConfig(free_space_loss="bound")
    trunc = LossConfig(free_space_loss="truncated", free_truncation=0.25)
    assert sdf_losses(t, flat, d, valid, bound)[1] == 0  # the paper's bound accepts it ...
    _, l_free = sdf_losses(t, flat, d, valid, trunc)  # ... the truncated target does not: |0.03 - 0.25| / 4
    assert torch.isclose(l_free, torch.tensor(0.22 / 4))
    capped = b.clone()
    capped[..., 0] = 0.25  # min(b, τ) = min(0.5, 0.25): zero loss exactly at the truncated distance
    assert sdf_losses(t, capped, d, valid, trunc)[1].abs() < 1e-7


def test_band_width_in_voxels_moves_samples_between_band_and_free_space():
    t, d, valid = samples()
    b = (d[..., None] - t)
    cfg = LossConfig(sdf_threshold_voxels=1.5)
    near, free = sdf_masks(b, cfg, band_threshold(cfg, torch.tensor([0.4])))  # t = 0.6 > 0.5
    assert near[0, 0].tolist() == [True, True, True, True] and not free.any()
    near, _ = sdf_masks(b, cfg, band_threshold(cfg, torch.tensor([0.01])))  # t = 0.015 < 0.02
    assert not near.any()
    with pytest.raises(ValueError, match="voxel"):
        sdf_losses(t, b, d, valid, cfg)
    with pytest.raises(ValueError, match="sdf_threshold_voxels"):
        LossConfig(sdf_threshold_voxels=0.0)
    with pytest.raises(ValueError, match="free_space_loss"):
        LossConfig(free_space_loss="exact")
