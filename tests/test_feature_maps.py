"""Feature-map pictures and the multi-view consistency score."""
import matplotlib

matplotlib.use("Agg")
import pytest
import torch

from spa_lite.model.encoder import build_encoder
from spa_lite.probe.feature_maps import (backproject, consistency_score, correspondences, feature_map_study,
                                         patch_feature_maps, pca_rgb, plot_feature_maps, sample_features,
                                         world_point_maps)
from spa_lite.probe.synthetic import SyntheticViews


@pytest.fixture(scope="module")
def sample():
    return SyntheticViews(scenes=1, views=3, size=48, seed=3)[0]


def test_correspondences_are_the_same_world_point(sample):
    d, K, c2w = sample["depth"].double(), sample["K"].double(), sample["cam2world"].double()
    c = correspondences(d, K, c2w, 0, 1, 400, generator=torch.Generator().manual_seed(0))
    assert len(c["uv_a"]) > 100, "neighbouring ring views must overlap"
    world = world_point_maps(d, K, c2w).double()  # [V, 3, H, W]
    pa = sample_features(world[0], c["uv_a"], (48, 48))
    pb = sample_features(world[1], c["uv_b"], (48, 48))
    # bilinear interpolation of a piecewise-smooth surface: within a few pixels' footprint (~4 cm at 2 m)
    assert (pa - pb).norm(dim=-1).median() < 0.03
    pr = sample_features(world[1], c["uv_rand"], (48, 48))
    assert (pa - pr).norm(dim=-1).median() > 0.2


def test_visibility_check_rejects_points_whose_depth_disagrees(sample):
    d = sample["depth"].clone()
    d[1] = d[1] * 1.5  # view 1 now "sees" everything 50% further away: nothing is consistent
    args = (sample["K"].double(), sample["cam2world"].double(), 0, 1, 400)
    clean = correspondences(sample["depth"].double(), *args, generator=torch.Generator().manual_seed(0))
    bad = correspondences(d.double(), *args, generator=torch.Generator().manual_seed(0))
    assert len(bad["uv_a"]) < 0.05 * len(clean["uv_a"]), (len(bad["uv_a"]), len(clean["uv_a"]))
    two = {k: v[:2] for k, v in sample.items() if isinstance(v, torch.Tensor)}
    blind = two["depth"].clone()
    blind[1] = 0.0  # view 1 has no valid depth: no pair can be matched either way
    with pytest.raises(ValueError, match="no pixel"):
        consistency_score(torch.randn(2, 4, 6, 6), blind, two["K"], two["cam2world"])


def test_features_of_3d_position_score_higher_than_random_features(sample):
    d, K, c2w = sample["depth"], sample["K"], sample["cam2world"]
    geo = consistency_score(world_point_maps(d, K, c2w), d, K, c2w)
    noise = consistency_score(torch.randn(3, 16, 48, 48, generator=torch.Generator().manual_seed(0)), d, K, c2w)
    assert geo["matched"] > 0.95 and geo["difference"] > 0.5, geo
    assert abs(noise["difference"]) < 0.05, noise
    assert geo["n_matched"] > 500
    # the same score at patch resolution (what an encoder gives): still clearly consistent
    coarse = torch.nn.functional.avg_pool2d(world_point_maps(d, K, c2w), 8)  # [V, 3, 6, 6]
    assert consistency_score(coarse, d, K, c2w)["difference"] > 0.3
    # per-view features (the same in every pixel of a view, different between views): not consistent
    per_view = torch.randn(3, 8, 1, 1, generator=torch.Generator().manual_seed(1)).expand(3, 8, 48, 48)
    assert consistency_score(per_view, d, K, c2w)["difference"] == pytest.approx(0.0, abs=1e-9)


def test_backproject_inverts_the_pinhole_projection(sample):
    d, K, c2w = sample["depth"].double(), sample["K"].double(), sample["cam2world"].double()
    pts = backproject(d[:1], K[:1], c2w[:1])[0]  # [H, W, 3]
    from spa_lite.probe.feature_maps import project
    valid = d[0] > 0
    uv, z = project(pts[valid], K[0], c2w[0])
    i, j = valid.nonzero().unbind(1)
    torch.testing.assert_close(uv, torch.stack([j, i], -1).double() + 0.5, atol=1e-4, rtol=0)
    torch.testing.assert_close(z, d[0][valid], atol=1e-5, rtol=1e-5)


def test_pca_rgb_is_joint_robust_and_in_range():
    g = torch.Generator().manual_seed(0)
    latent = torch.randn(2, 3, 8, 8, generator=g)
    mix = torch.randn(32, 3, generator=g)
    feats = torch.einsum("dk,vkhw->vdhw", mix, latent)  # rank-3 features, [2, 32, 8, 8]
    rgb, info = pca_rgb(feats)
    assert rgb.shape == (2, 8, 8, 3) and rgb.min() >= 0 and rgb.max() <= 1
    assert float(info["explained"].sum()) == pytest.approx(1.0, abs=1e-6)
    # 1..99th percentile scaling: about 1% clipped at each end per channel
    assert 0.0 < float((rgb == 0).float().mean()) < 0.05
    # joint fit: identical features in two views give identical pictures
    same = torch.cat([feats[:1], feats[:1]])
    rgb2, _ = pca_rgb(same)
    assert torch.equal(rgb2[0], rgb2[1])
    # sign is fixed: negating the features' mean-free part does not flip colours arbitrarily → deterministic
    assert torch.equal(pca_rgb(feats)[0], rgb)


def test_patch_feature_maps_and_study_with_a_real_encoder(sample, tmp_path):
    enc = build_encoder("tiny", seed=0)
    enc.train()
    fm = patch_feature_maps(enc, sample["rgb"])
    assert fm.shape == (3, 192, 6, 6) and enc.training
    out = feature_map_study(["random:tiny", ("mine", enc)], sample, points_per_pair=64)
    assert set(out["maps"]) == {"random:tiny", "mine"}
    assert out["maps"]["mine"].shape == (3, 6, 6, 3)
    for s in out["scores"].values():
        assert set(s) >= {"matched", "random", "difference", "ratio", "n_matched"}
    fig = plot_feature_maps(sample["rgb"], out["maps"], out["scores"])
    assert len(fig.axes) == 3 * 3
    fig.savefig(tmp_path / "f.png")


def test_bad_input(sample):
    with pytest.raises(ValueError, match="at least 2 views"):
        consistency_score(torch.zeros(1, 4, 6, 6), sample["depth"][:1], sample["K"][:1], sample["cam2world"][:1])
    with pytest.raises(ValueError, match="percentiles"):
        pca_rgb(torch.zeros(2, 4, 3, 3), percentiles=(99.0, 1.0))
