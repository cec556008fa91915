"""Held-out report with controls (train/heldout.py) and the learned-geometry tools (train/geometry.py)."""
import math

import numpy as np
import pandas as pd
import pytest
import torch

from spa_lite.pretrain import run
from spa_lite.train import heldout
from spa_lite.train.geometry import chamfer, depth_points, sdf_mesh
from spa_lite.train.heldout import _baseline, _view_rows, heldout_report, summarize
from spa_lite.train.synthetic import SyntheticRooms

FAST = dict(img_size=32, grid_x=8, grid_y=8, grid_z=4, rays_per_view=32, n_samples=8, n_importance=4,
            batch_size=1, progress=False, ckpt_every=50)


def sphere_volume(n=24, radius=0.4, half=0.6):
    bounds = torch.tensor([[-half] * 3, [half] * 3])
    c = (torch.arange(n) + 0.5) / n * 2 * half - half
    x, y, z = torch.meshgrid(c, c, c, indexing="ij")
    return (torch.stack([x, y, z], -1).norm(dim=-1) - radius), bounds


def test_sphere_mesh_lands_on_the_sphere_in_world_units_and_chamfer_sees_a_shift():
    sdf, bounds = sphere_volume()
    verts, faces = sdf_mesh(sdf / 2.0, bounds)  # an SDF in a working frame (metres / 2), the box in metres
    voxel = 1.2 / 24
    r = np.linalg.norm(verts, axis=1)
    assert abs(r.mean() - 0.4) < 0.1 * voxel and r.std() < 0.1 * voxel
    assert np.abs(verts.mean(0)).max() < 0.02 * voxel  # centred: the voxel-centre offset is right
    u = np.random.default_rng(0).normal(size=(100000, 3))  # dense, so the NN distance is not the sampling
    truth = 0.4 * u / np.linalg.norm(u, axis=1, keepdims=True)
    exact = chamfer(verts, truth)
    # vertices lie on the sphere (accuracy ≪ a voxel); completeness is bounded by the vertex spacing
    assert exact["accuracy"] < 0.1 * voxel and exact["chamfer"] < 0.5 * voxel
    shifted = chamfer(verts + np.array([0.1, 0, 0]), truth)
    assert shifted["accuracy"] > 0.03 and shifted["chamfer"] > 0.03
    assert sdf_mesh(torch.ones(4, 4, 4), bounds) is None  # no zero crossing: no mesh
    assert math.isnan(chamfer(None, truth)["chamfer"])


def test_depth_points_are_the_backprojected_valid_pixels_inside_the_box():
    s = SyntheticRooms(scenes=1, views=2, size=16, seed=0)[0]
    pts = depth_points(s["depth"], s["K"], s["cam2world"])
    assert pts.shape[0] == int((s["depth"] > 0).sum())
    assert pts[:, 2].min() > -1e-4 and pts[:, 2].max() < 2.5 + 1e-4  # inside the room (floor 0, ceiling 2.5)
    box = torch.tensor([[-10.0, -10.0, -1.0], [10.0, 10.0, 0.5]])
    assert (depth_points(s["depth"], s["K"], s["cam2world"], box)[:, 2] <= 0.5).all()


def test_view_scores_and_the_per_view_mean_baseline_by_hand():
    rgb = torch.zeros(1, 3, 2, 2)
    rgb[0, :, 0, 0] = 1.0  # one white pixel of four
    depth = torch.tensor([[[1.0, 2.0], [0.0, 4.0]]])  # one invalid pixel
    b_rgb, b_d = _baseline(rgb, depth)
    assert torch.allclose(b_d[0], torch.full((2, 2), 7.0 / 3))  # mean over the 3 valid pixels
    rows = _view_rows(b_rgb, b_d, rgb, depth, [0])
    mse = ((2 / 3) ** 2 + 2 * (1 / 3) ** 2) / 3  # per channel, over the valid pixels (0,0), (0,1), (1,1)
    assert rows["psnr"][0] == pytest.approx(-10 * math.log10(mse), rel=1e-5)
    rel = (abs(7 / 3 - 1) / 1 + abs(7 / 3 - 2) / 2 + abs(7 / 3 - 4) / 4) / 3
    assert rows["depth_abs_rel"][0] == pytest.approx(rel, rel=1e-5)


def test_report_has_every_control_paired_verdicts_and_resumes(tmp_path, monkeypatch):
    train = SyntheticRooms(scenes=2, views=3, size=32, seed=0)
    val = SyntheticRooms(scenes=3, views=3, size=32, seed=1)
    r = run("spa", "tiny", data=train, out=tmp_path / "spa", steps=2, semantic_loss=False, **FAST)
    rep = heldout_report([r], val, out=tmp_path / "rep", n_boot=200, progress=False)
    v = rep["variants"]
    for name in ("trained", "mean_features", "untrained", "per_view_mean", "trained_novel", "mean_features_novel",
                 "untrained_novel", "per_view_mean_novel"):
        assert set(v[name]) >= {"psnr", "depth_abs_rel"}, name
        assert v[name]["psnr"]["lo"] <= v[name]["psnr"]["estimate"] <= v[name]["psnr"]["hi"]
    assert "chamfer_m" in v["trained"] and "chamfer_m" not in v["per_view_mean"]
    for control in ("mean_features", "untrained", "per_view_mean"):
        d = rep["differences"][f"trained − {control}"]["depth_abs_rel"]
        assert d["verdict"].startswith(("trained", control, "trained vs"))
    rec = pd.read_csv(tmp_path / "rep" / "heldout_records.csv")
    assert rec.groupby("variant").size()["trained"] == 9 and rec.groupby("variant").size()["trained_novel"] == 3
    assert rep["n_scenes"] == 3 and rep["params"]["runs"] == [str(r)]
    # a rerun reads the cached records instead of rendering again
    monkeypatch.setattr(heldout, "evaluate_run", lambda *a, **k: (_ for _ in ()).throw(AssertionError("re-ran")))
    again = heldout_report([r], val, out=tmp_path / "rep", n_boot=200, progress=False)
    assert again["variants"] == rep["variants"]


def test_mae_report_and_untrained_control_is_the_step_0_model(tmp_path):
    data = SyntheticRooms(scenes=2, views=2, size=32, seed=0)
    r = run("mae", "tiny", data=data, out=tmp_path / "mae", steps=3, img_size=32, batch_size=1, progress=False)
    rep = heldout_report(r, data, n_boot=100, progress=False)
    assert set(rep["variants"]) == {"trained", "untrained", "per_view_mean"}
    a, b = heldout.untrained_model(r), heldout.untrained_model(r)
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))
    with pytest.raises(ValueError, match="run_dirs"):
        heldout_report([], data)


def test_sample_subset_is_spread_over_the_whole_dataset():
    from spa_lite.train.heldout import sample_indices

    assert sample_indices(5, None) == [0, 1, 2, 3, 4] and sample_indices(5, 9) == [0, 1, 2, 3, 4]
    idx = sample_indices(32, 16)  # a 4-family mix stored family by family: 4 of each
    assert len(idx) == 16 and idx[0] == 0 and idx[-1] == 31
    assert [sum(8 * f <= i < 8 * (f + 1) for i in idx) for f in range(4)] == [4, 4, 4, 4]


def test_compare_pairs_two_configurations_on_the_same_views():
    from spa_lite.train.heldout import compare

    rng = np.random.default_rng(0)
    rows = pd.DataFrame({"variant": "trained", "run": "r", "scene_id": np.repeat([f"s{i}" for i in range(12)], 3),
                         "sample": np.repeat(np.arange(12), 3), "view": np.tile([0, 1, 2], 12),
                         "psnr": rng.normal(15, 2, 36), "depth_abs_rel": rng.uniform(0.2, 0.6, 36)})
    better = rows.assign(psnr=rows["psnr"] + 0.5, run="r2")  # another run, +0.5 dB on every view
    out = compare(better, rows, "b", "a", n_boot=300)
    assert out["psnr"]["estimate"] == pytest.approx(0.5) and out["psnr"]["lo"] == pytest.approx(0.5)
    assert out["psnr"]["verdict"].startswith("b better than a")
    assert out["depth_abs_rel"]["estimate"] == pytest.approx(0.0)
    assert "no difference resolved" in out["depth_abs_rel"]["verdict"]
