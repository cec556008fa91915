"""Feature-map pictures, the multi-view consistency score, the patch-matching accuracy and their controls."""
import matplotlib

matplotlib.use("Agg")
import numpy as np
import pytest
import torch

from spa_lite.model.encoder import build_encoder
from spa_lite.probe.correspondence import matching_rows, patch_pairs, project
from spa_lite.probe.feature_maps import (CONTROLS, ORACLE, ORACLE_L2, RGB_CONTROLS, RGB_MEAN, RGB_PIXELS, ScoreRows,
                                         backproject, check_parameters, collect_scores, consistency_score,
                                         control_feature_maps, correspondences, feature_map_study, format_table,
                                         patch_feature_maps, patch_matching_accuracy, pca_rgb, plot_feature_maps,
                                         sample_features, summarise_scores, world_point_maps)
from spa_lite.probe.synthetic import SyntheticViews
from spa_lite.stats import paired_difference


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
    out = feature_map_study(["random:tiny", ("mine", enc)], sample, points_per_pair=64,
                            controls=["rgb_pixels", "oracle"])
    assert list(out["maps"]) == ["random:tiny", "mine", RGB_PIXELS, ORACLE]
    assert out["kinds"] == {"random:tiny": "encoder", "mine": "encoder", RGB_PIXELS: "control", ORACLE: "oracle"}
    assert out["maps"]["mine"].shape == (3, 6, 6, 3) and out["maps"][ORACLE].shape == (3, 6, 6, 3)
    for s in out["scores"].values():
        assert set(s) >= {"matched", "random", "difference", "ratio", "n_matched", "accuracy", "chance", "n_queries"}
        assert s["chance"] == pytest.approx(1 / 36)
    # the same seeded encoder under two names scores identically
    assert out["scores"]["random:tiny"] == out["scores"]["mine"]
    fig = plot_feature_maps(sample["rgb"], out["maps"], out["scores"])
    assert len(fig.axes) == 5 * 3
    fig.savefig(tmp_path / "f.png")


# --- patch correspondences and the patch-matching accuracy ---------------------------------------

def _only(patches, a):
    """The patch pairs whose query view is ``a``."""
    keep = patches["view_a"] == a
    return {k: (v[keep] if v.ndim else v) for k, v in patches.items()}


def test_corresponding_patch_contains_the_reprojected_centre_pixel(sample):
    d, K, c2w = sample["depth"].double(), sample["K"].double(), sample["cam2world"].double()
    pp = patch_pairs(d, K, c2w, (6, 6))
    assert int(pp["candidates"]) == 36 and len(pp["query"]) > 30
    world = world_point_maps(d, K, c2w).double()  # [V, 3, 48, 48]
    for a, b, q, t in zip(*(pp[k].tolist() for k in ("view_a", "view_b", "query", "target"))):
        i, j = (q // 6) * 8 + 4, (q % 6) * 8 + 4  # centre pixel of an 8-px patch
        uv, z = project(world[a, :, i, j][None], K[b], c2w[b])
        u, v = float(uv[0, 0]), float(uv[0, 1])
        assert t == int(v // 8) * 6 + int(u // 8)
        # visible: b's surface at that pixel is the same 3D point, up to the pixel's footprint (which
        # grows with range and at grazing angles on the floor: a tenth of the range)
        assert (world[b, :, int(v), int(u)] - world[a, :, i, j]).norm() < 0.1 * float(z)
    # a view paired with an identical copy of itself: every patch corresponds to itself
    same = {k: torch.stack([sample[k][0], sample[k][0]]).double() for k in ("depth", "K", "cam2world")}
    pp2 = patch_pairs(same["depth"], same["K"], same["cam2world"], (6, 6))
    assert len(pp2["query"]) == 2 * 36 and torch.equal(pp2["query"], pp2["target"])


def test_matching_accuracy_is_exact_on_hand_built_features(sample):
    d, K, c2w = sample["depth"], sample["K"], sample["cam2world"]
    pp = _only(patch_pairs(d, K, c2w, (6, 6)), 0)  # queries of view 0 only
    feats = torch.zeros(3, 36, 6, 6, dtype=torch.float64)
    eye = torch.eye(36, dtype=torch.float64)
    for b in (1, 2):
        feats[b] = eye.reshape(36, 6, 6)  # candidates: one-hot of their own patch id
    q0 = pp["query"][pp["view_b"] == 1]
    t0 = pp["target"][pp["view_b"] == 1]
    assert len(q0) > 10
    sub = {k: (v[pp["view_b"] == 1] if v.ndim else v) for k, v in pp.items()}
    feats[0].reshape(36, 36)[:, q0] = eye[:, t0]  # each query carries the one-hot id of its true correspondence
    for center in (False, True):
        hits = matching_rows(feats, sub, center=center)
        assert torch.equal(hits, torch.ones_like(hits)), center
    # relabel the candidates by every cyclic shift: on average over the 36 shifts, exactly chance
    total = 0.0
    for k in range(36):
        shifted = eye[:, (torch.arange(36) + k) % 36].reshape(1, 36, 6, 6).expand(2, 36, 6, 6)
        total += float(matching_rows(torch.cat([feats[:1], shifted]), sub, center=False).mean())
    mean = total / 36
    assert mean == pytest.approx(1 / 36, abs=1e-12)
    # a constant feature: every candidate ties, so each query scores exactly 1 / candidates
    acc = patch_matching_accuracy(torch.ones(3, 4, 6, 6), d, K, c2w)
    assert acc["accuracy"] == pytest.approx(1 / 36, abs=1e-12) and acc["chance"] == pytest.approx(1 / 36)


def test_oracle_matches_patches_better_than_rgb_on_the_analytic_scene():
    views = SyntheticViews(scenes=4, views=3, size=32, seed=1)
    rows = collect_scores([], views, samples=4, controls=list(CONTROLS), patch_size=8, points_per_pair=64)
    assert len(rows.query_scene) > 50 and float(rows.chance.mean()) == pytest.approx(1 / 16)
    chance = 1 / 16
    for rgb in RGB_CONTROLS:
        diff = paired_difference(rows.hits[ORACLE_L2], rows.hits[rgb], rows.query_scene, n_boot=500)
        assert diff.lo > 0, (rgb, diff)
    assert float(rows.hits[ORACLE_L2].mean()) > 5 * chance
    assert float(rows.hits[ORACLE].mean()) > 3 * chance  # cosine: far above chance, though no ceiling
    table = summarise_scores(rows, n_boot=200)
    orow = table.set_index("source").loc[ORACLE_L2]
    assert bool(orow["claim_accuracy"]) and orow["accuracy_vs_rgb_lo"] > 0
    assert orow["rgb_ref_accuracy"] in RGB_CONTROLS
    assert table.set_index("source").loc[RGB_PIXELS, "claim_accuracy"] is None


def test_controls_are_the_patches_pixels_colour_and_position(sample):
    img = sample["rgb"]  # [3, 3, 48, 48]
    px = control_feature_maps("rgb_pixels", sample, img, (6, 6))
    assert px.shape == (3, 3 * 64, 6, 6)
    torch.testing.assert_close(px[1, :, 2, 4].reshape(3, 8, 8), img[1, :, 16:24, 32:40])
    mean = control_feature_maps("rgb_mean", sample, img, (6, 6))
    torch.testing.assert_close(mean[2, :, 5, 0], img[2, :, 40:48, 0:8].mean(dim=(1, 2)))
    pos = control_feature_maps("position", sample, img, (6, 6))
    # patch (row 0, column 5) of 6: centre (5.5 / 6, 0.5 / 6) of the image, i.e. (5/6, -5/6) in [-1, 1]
    assert torch.equal(pos[0], pos[2]) and pos[0, :, 0, 5].tolist() == pytest.approx([5 / 6, -5 / 6])
    ora = control_feature_maps("oracle", sample, img, (6, 6))
    world = world_point_maps(sample["depth"], sample["K"], sample["cam2world"])
    torch.testing.assert_close(ora[0, :, 3, 3], world[0, :, 24:32, 24:32].mean(dim=(1, 2)), atol=1e-5, rtol=0)


def test_table_intervals_pairing_and_claim_rule():
    n = 40
    scenes = np.repeat(np.arange(8), 5).astype(str)
    rng = np.random.default_rng(0)
    base = rng.random(n)
    rows = ScoreRows(kinds={"enc": "encoder", RGB_PIXELS: "control", RGB_MEAN: "control", "same": "encoder"},
                     pair_scene=scenes, query_scene=scenes, chance=np.full(n, 0.25), samples=8)
    for name, shift in (("enc", 0.1), (RGB_PIXELS, 0.0), (RGB_MEAN, -0.05), ("same", 0.0)):
        rows.matched[name], rows.random[name] = base + shift, np.zeros(n)
        rows.hits[name] = np.clip(base + shift, 0, 1)
    t = summarise_scores(rows, n_boot=300).set_index("source")
    assert t.loc["enc", "consistency_vs_rgb"] == pytest.approx(0.1)
    assert t.loc["enc", "consistency_vs_rgb_lo"] == pytest.approx(0.1)  # a constant paired shift has no spread
    assert t.loc["enc", "rgb_ref_consistency"] == RGB_PIXELS and bool(t.loc["enc", "claim_consistency"])
    assert not t.loc["same", "claim_consistency"]  # equal to the RGB control: no claim
    for k in ("consistency", "accuracy"):
        assert (t[f"{k}_lo"] <= t[k]).all() and (t[k] <= t[f"{k}_hi"]).all()
    assert t.loc["enc", "scenes"] == 8 and t.loc["enc", "chance"] == pytest.approx(0.25)
    assert summarise_scores(rows, n_boot=300).equals(summarise_scores(rows, n_boot=300))  # same seed, same numbers
    md = format_table(summarise_scores(rows, n_boot=300))
    assert "claimed only above the raw-RGB control" in md and md.count("\n|") >= 5


def test_bad_input(sample):
    d, K, c2w = sample["depth"], sample["K"], sample["cam2world"]
    with pytest.raises(ValueError, match="at least 2 views"):
        consistency_score(torch.zeros(1, 4, 6, 6), d[:1], K[:1], c2w[:1])
    with pytest.raises(ValueError, match="percentiles"):
        pca_rgb(torch.zeros(2, 4, 3, 3), percentiles=(99.0, 1.0))
    with pytest.raises(ValueError, match="similarity='dot'"):
        patch_matching_accuracy(torch.zeros(3, 4, 6, 6), d, K, c2w, similarity="dot")
    with pytest.raises(ValueError, match="does not tile"):
        patch_matching_accuracy(torch.zeros(3, 4, 5, 5), d, K, c2w)
    with pytest.raises(ValueError, match="depth_tol=0"):
        patch_matching_accuracy(torch.zeros(3, 4, 6, 6), d, K, c2w, depth_tol=0)
    with pytest.raises(ValueError, match="controls='pixels'"):
        collect_scores([], [sample], controls=["pixels"], patch_size=8)
    with pytest.raises(ValueError, match="patch_size=None"):
        collect_scores([], [sample], controls=["rgb_mean"])
    with pytest.raises(ValueError, match="samples=0"):
        collect_scores(["random:tiny"], [sample], samples=0)
    ok = dict(encoders=["random:tiny"], controls=["oracle"], views=4, scenes=2, score_samples=2, points_per_pair=8,
              depth_tol=0.05, similarity="cosine", n_boot=10, level=0.95)
    check_parameters(**ok)
    for key, bad in (("views", 1), ("level", 1.0), ("n_boot", 0), ("similarity", "dot"), ("controls", ["x"]),
                     ("score_samples", 0)):
        with pytest.raises(ValueError, match=key):
            check_parameters(**{**ok, key: bad})
    with pytest.raises(ValueError, match="at least one feature source"):
        check_parameters(**{**ok, "encoders": [], "controls": []})
