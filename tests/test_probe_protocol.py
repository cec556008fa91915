"""Probe protocols (controlled default vs the paper's), early stopping, poolings as part of the key."""
import json

import pytest
import torch

from spa_lite.probe import PROTOCOLS, ProbeConfig, dataset_options, fit_probe, run_probe, run_probes, train_probe
from spa_lite.probe.features import grid_pool
from spa_lite.probe.protocol import get_protocol, split_scenes
from spa_lite.probe.synthetic import SyntheticViews
from spa_lite.probe.train import predict


@pytest.fixture(scope="module")
def views():
    return SyntheticViews(scenes=10, views=3, size=32, seed=0), SyntheticViews(scenes=3, views=3, size=32, seed=1)


def test_grid2x2_pooling_averages_the_four_image_quadrants():
    tokens = torch.arange(2 * 16 * 3, dtype=torch.float32).reshape(2, 16, 3)  # a 4x4 patch grid, row-major
    out = grid_pool(tokens)
    assert out.shape == (2, 12)
    g = tokens.reshape(2, 4, 4, 3)
    expect = torch.cat([g[:, :2, :2].mean((1, 2)), g[:, :2, 2:].mean((1, 2)),
                        g[:, 2:, :2].mean((1, 2)), g[:, 2:, 2:].mean((1, 2))], dim=1)
    torch.testing.assert_close(out, expect)
    with pytest.raises(ValueError, match="square grid"):
        grid_pool(torch.zeros(1, 12, 3))


def test_early_stopping_returns_the_best_validation_epoch():
    g = torch.Generator().manual_seed(0)
    x, y = torch.randn(256, 16, generator=g), torch.randn(256, 7, generator=g)  # noise: overfits quickly
    xv, yv = torch.randn(64, 16, generator=g), torch.randn(64, 7, generator=g)
    probe, info = fit_probe(x, y, ProbeConfig(epochs=40, batch_size=32), seed=0, progress=False,
                            val=(xv, yv), patience=3)
    best = min(info["val_mse"])
    assert info["best_epoch"] == info["val_mse"].index(best) + 1
    assert info["epochs_run"] == min(40, info["best_epoch"] + 3)
    with torch.no_grad():
        assert float(((probe(xv) - yv) ** 2).mean()) == pytest.approx(best, rel=1e-5)
    # without validation nothing changes from Appendix F's plain training
    p_plain = train_probe(x, y, ProbeConfig(epochs=3, batch_size=32), seed=1, progress=False)
    p_fit, info = fit_probe(x, y, ProbeConfig(epochs=3, batch_size=32), seed=1, progress=False)
    assert torch.equal(predict(p_plain, x), predict(p_fit, x)) and info["epochs_run"] == 3
    with pytest.raises(ValueError, match="patience=2 needs validation pairs"):
        fit_probe(x, y, ProbeConfig(epochs=3), patience=2, progress=False)


def test_paper_protocol_trains_every_epoch_on_every_training_scene(tmp_path, views):
    cfg = ProbeConfig(epochs=4, batch_size=16)
    paper = run_probe("random:tiny", views, tmp_path / "paper", seeds=1, cfg=cfg, protocol="paper", progress=False)
    ctrl = run_probe("random:tiny", views, tmp_path / "ctrl", seeds=1, cfg=cfg, progress=False)
    assert paper["params"]["protocol"] == "paper" and ctrl["params"]["protocol"] == "controlled"
    assert paper["params"]["split"]["val_scenes"] == 0 and paper["params"]["split"]["train_scenes"] == 10
    assert ctrl["params"]["split"]["val_scenes"] == 1 and ctrl["params"]["split"]["train_scenes"] == 9
    assert paper["epochs"]["run"] == [4] and paper["val_error"] is None
    assert ctrl["val_error"] is not None
    assert paper["params"]["train_pairs"] == ctrl["params"]["train_pairs"] == 10 * 6  # the dataset's train split


def test_poolings_are_part_of_the_result_key(tmp_path, views):
    res = run_probes(["random:tiny"], views, tmp_path / "o", poolings=["cls", "grid2x2"], seeds=1,
                     cfg=ProbeConfig(epochs=1, batch_size=16), progress=False)
    assert [r["params"]["pooling"] for r in res] == ["cls", "grid2x2"]
    assert res[1]["params"]["feature_dim"] == 2 * 4 * 192
    on_disk = json.loads((tmp_path / "o" / "random_tiny__grid2x2" / "result.json").read_text())
    assert on_disk["params"]["pooling"] == "grid2x2" and (tmp_path / "o" / "random_tiny" / "result.json").is_file()
    with pytest.raises(ValueError, match="poolings='max' is not a readout"):
        run_probes(["random:tiny"], views, tmp_path / "x", poolings=["max"], progress=False)
    with pytest.raises(ValueError, match="pooling='cls' and poolings"):
        run_probes(["random:tiny"], views, tmp_path / "x", poolings=["cls"], pooling="cls", progress=False)


def test_protocols_split_scenes_and_name_their_data():
    assert split_scenes(["s0", "s0", "s1", "s2", "s3"], 0.0) == (["s0", "s1", "s2", "s3"], [])
    fit, val = split_scenes([f"s{i:02d}" for i in range(30)], 0.1)
    assert val == ["s27", "s28", "s29"] and len(fit) == 27
    assert dataset_options("paper") == {}
    assert dataset_options("controlled") == {"view_sampling": "window", "window": 9}  # 90° of a 32-frame orbit
    assert set(PROTOCOLS) == {"paper", "controlled"}
    with pytest.raises(ValueError, match="protocol='fast' is not allowed"):
        get_protocol("fast")
    with pytest.raises(ValueError, match="window=9 is not used by protocol='paper'"):
        dataset_options("paper", window=9)
    with pytest.raises(ValueError, match="too few"):
        split_scenes(["only"], 0.1)


def test_bad_probe_arguments_name_them(tmp_path, views):
    with pytest.raises(ValueError, match="protocol='appendix' is not allowed"):
        run_probe("random:tiny", views, tmp_path / "x", protocol="appendix", progress=False)
    with pytest.raises(ValueError, match="n_boot=5 is out of range"):
        run_probe("random:tiny", views, tmp_path / "x", n_boot=5, progress=False)
    with pytest.raises(ValueError, match="encoders=\\[\\] must name at least one encoder"):
        run_probes([], views, tmp_path / "x", progress=False)
