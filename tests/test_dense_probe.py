"""Dense 3D probes (issue 26, item 3): depth and normals from frozen patch features."""
import math

import pandas as pd
import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F

from spa_lite.data.surface import angular_error_deg, camera_points, normals_from_depth, world_points
from spa_lite.probe.dense import (DenseProbeConfig, constant_map, image_metrics, run_dense_probe, run_dense_probes)
from spa_lite.probe.synthetic import PaintedViews, intrinsics


def test_normals_of_an_analytic_plane_are_exact():
    K = intrinsics(32).float()
    # the plane z_cam = 2 + 0.5·x_cam: depth along each pixel ray
    i, j = torch.meshgrid(torch.arange(32) + 0.5, torch.arange(32) + 0.5, indexing="ij")
    xr = (j - K[0, 2]) / K[0, 0]
    depth = 2.0 / (1 - 0.5 * xr)
    n, ok = normals_from_depth(depth.double(), K.double())
    true = torch.tensor([0.5, 0.0, -1.0], dtype=torch.float64)
    true = true / true.norm()  # facing the camera (−z)
    assert ok[1:-1, 1:-1].all() and not ok[0].any()
    assert angular_error_deg(n[ok], true.expand(int(ok.sum()), 3)).max() < 1e-4
    p = camera_points(depth.double(), K.double())
    assert torch.allclose(p[..., 2], depth.double())
    c2w = torch.eye(4, dtype=torch.float64)
    c2w[:3, 3] = torch.tensor([1.0, 2.0, 3.0])
    assert torch.allclose(world_points(depth.double(), K.double(), c2w), p + c2w[:3, 3])


def test_scale_invariant_depth_metrics_by_hand():
    depth = torch.tensor([[[1.0, 2.0], [4.0, 0.0]]])
    valid = depth > 0
    perfect = torch.log(depth.clamp_min(1e-6) * 3.0)[:, None]  # right up to a scale: median scaling removes it
    m = image_metrics("depth", perfect, depth, valid)
    assert m["abs_rel"][0] == pytest.approx(0.0, abs=1e-6) and m["delta1"][0] == 1.0
    flat = torch.zeros(1, 1, 2, 2)  # predicts the median (2) everywhere: |2−1|/1, 0, |2−4|/4
    m = image_metrics("depth", flat, depth, valid)
    assert m["abs_rel"][0] == pytest.approx((1.0 + 0.0 + 0.5) / 3)
    assert m["delta1"][0] == pytest.approx(1 / 3)


def test_constant_map_is_each_pixels_mean_log_depth():
    d = torch.tensor([[[1.0, 4.0, 0.0]], [[2.0, 8.0, 0.0]]])  # two images; the last pixel is never valid
    c = constant_map("depth", d, d > 0)
    m = [0.5 * math.log(2.0), 0.5 * (math.log(4.0) + math.log(8.0))]
    assert torch.allclose(c[0, 0], torch.tensor([m[0], m[1], (math.log(8.0) + math.log(4.0) + math.log(2.0)) / 4]),
                          atol=1e-6)
    n = torch.zeros(2, 1, 3, 3)
    n[..., 2] = -1.0
    assert torch.allclose(constant_map("normals", n, torch.ones(2, 1, 3, dtype=torch.bool))[:, 0, 0],
                          torch.tensor([0.0, 0.0, -1.0]))


def _depth_in_red(s):
    rgb = s["rgb"].clone()
    rgb[:, 0] = s["depth"] / 4.0
    return rgb


def DepthViews(scenes, seed):
    """SyntheticViews whose red channel carries the depth (÷ 4), so an encoder can read it."""
    return PaintedViews(_depth_in_red, scenes=scenes, views=3, size=32, seed=seed)


class DepthTokens(nn.Module):
    """Patch tokens that *are* the log-depth of the patch's 8×8 pixels (a perfectly informative encoder)."""

    def __init__(self):
        super().__init__()
        self.w = nn.Parameter(torch.zeros(1))

    def forward_features(self, img):
        logd = torch.log((img[:, :1] * 4.0).clamp_min(1e-3))
        tok = F.pixel_unshuffle(logd, 8).flatten(2).transpose(1, 2)  # [B, 16, 64]
        return {"cls": tok.mean(1), "patch_tokens": tok}


@pytest.fixture(scope="module")
def depth_data():
    return DepthViews(30, 0), DepthViews(8, 1)


def test_an_encoder_whose_tokens_are_depth_scores_near_perfect_and_noise_at_the_constant(depth_data, tmp_path):
    cfg = DenseProbeConfig()
    res = run_dense_probes([DepthTokens()], depth_data, tmp_path, tasks=("depth",), controls=("constant", "noise"),
                           cfg=cfg, progress=False, n_boot=200)
    by = {r["row"]: r for r in res}
    good, const, noise = by["DepthTokens"], by["control:constant"], by["control:noise"]
    assert good["fit"]["fit"] == "ok"
    c = const["interval"]["abs_rel"]
    assert c["estimate"] > 0.1  # the task is not trivial
    # measured: AbsRel 0.059 vs the constant map's 0.194 (train loss 0.006 vs 0.182) at the default budget
    assert good["interval"]["abs_rel"]["estimate"] < min(0.08, 0.4 * c["estimate"]), (good["interval"], c)
    assert good["interval"]["delta1"]["estimate"] > 0.95
    # noise carries nothing: within the constant's interval
    assert c["lo"] - 1e-3 <= noise["interval"]["abs_rel"]["estimate"] <= c["hi"] + 0.02, (noise["interval"], c)
    diffs = pd.read_csv(tmp_path / "differences.csv")
    row = diffs[(diffs["a"] == "control:constant") & (diffs["b"] == "DepthTokens")].iloc[0]
    assert row["difference"] > 0 and row["resolved_holm"]
    # a rerun reads the finished rows back
    again = run_dense_probe(DepthTokens(), depth_data, tmp_path / good["folder"], task="depth", cfg=cfg,
                            progress=False, n_boot=200)
    assert again["interval"] == good["interval"]


def test_normals_probe_and_bad_input(depth_data, tmp_path):
    r = run_dense_probe(DepthTokens(), depth_data, tmp_path / "n", task="normals", head="dpt",
                        cfg=DenseProbeConfig(epochs=3), progress=False, n_boot=100)
    assert set(r["interval"]) == {"angle_deg", "within_11.25", "within_22.5", "within_30"}
    assert 0.0 <= r["interval"]["angle_deg"]["estimate"] <= 180.0
    with pytest.raises(ValueError, match="task"):
        run_dense_probe(DepthTokens(), depth_data, tmp_path / "x", task="semantics")
    with pytest.raises(ValueError, match="head"):
        run_dense_probe(DepthTokens(), depth_data, tmp_path / "x", head="mlp")
    with pytest.raises(ValueError, match="control"):
        run_dense_probe("control:pose", depth_data, tmp_path / "x")
