"""The pose probe: learns the pose when features carry it, not from noise; frozen encoder; bad input."""
import json

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from spa_lite.model.encoder import build_encoder
from spa_lite.probe.__main__ import main as cli_main
from spa_lite.probe.geometry import pose_target, translation_scale
from spa_lite.probe.model import PoseProbe
from spa_lite.probe.run import format_table, run_probe, run_probes
from spa_lite.probe.synthetic import SyntheticViews
from spa_lite.probe.train import (ProbeConfig, make_pairs, mean_predictor, pair_errors, pair_indices, predict,
                                  train_probe)


def pose_pairs(n, seed):
    rng = np.random.default_rng(seed)
    a = np.tile(np.eye(4), (n, 1, 1))
    b = a.copy()
    # small relative rotations (up to ~60°) and translations, like nearby views of one object
    rel = Rotation.from_rotvec(rng.normal(size=(n, 3)) * 0.5)
    a[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    a[:, :3, 3] = rng.normal(size=(n, 3))
    b[:, :3, :3] = a[:, :3, :3] @ rel.as_matrix()
    b[:, :3, 3] = a[:, :3, 3] + np.einsum("nij,nj->ni", a[:, :3, :3], rng.normal(size=(n, 3)))
    return torch.tensor(a), torch.tensor(b)


def errors(pred, y):
    e = pair_errors(pred, y)
    return e["translation_error"].mean().item(), e["rotation_error_rad"].mean().item()


@pytest.fixture(scope="module")
def pose_data():
    a, b = pose_pairs(1024 + 256, seed=0)
    scale = translation_scale(a[:1024], b[:1024])
    y = pose_target(a, b, scale).float()
    return y[:1024], y[1024:]


def test_probe_head_shape_follows_appendix_f():
    p = PoseProbe(2 * 192)
    kinds = [type(m).__name__ for m in p.net]
    assert kinds == ["BatchNorm1d", "Linear", "ReLU", "Linear", "ReLU", "Linear", "ReLU", "Linear"]
    assert [m.out_features for m in p.net if isinstance(m, torch.nn.Linear)] == [512, 256, 128, 7]


def test_probe_reaches_near_zero_error_when_features_contain_the_pose(pose_data):
    y_tr, y_te = pose_data
    g = torch.Generator().manual_seed(1)
    feat = lambda y: torch.cat([y + 0.01 * torch.randn(y.shape, generator=g), torch.randn(len(y), 9, generator=g)], 1)
    probe = train_probe(feat(y_tr), y_tr, ProbeConfig(epochs=40), seed=0, progress=False)
    t, r = errors(predict(probe, feat(y_te)), y_te)
    t0, r0 = errors(mean_predictor(y_tr, len(y_te)), y_te)
    # measured: t ≈ 0.06 (normalised units, mean-predictor ≈ 0.9), r ≈ 0.085 rad (≈ 0.8): the MLP's fit floor
    assert t < 0.1 * t0 and t < 0.1, (t, t0)
    assert r < 0.15 * r0 and r < 0.1, (r, r0)


def test_probe_on_pure_noise_does_no_better_than_the_mean(pose_data):
    y_tr, y_te = pose_data
    g = torch.Generator().manual_seed(2)
    probe = train_probe(torch.randn(len(y_tr), 32, generator=g), y_tr, ProbeConfig(epochs=20), seed=0,
                        progress=False)
    t, r = errors(predict(probe, torch.randn(len(y_te), 32, generator=g)), y_te)
    t0, r0 = errors(mean_predictor(y_tr, len(y_te)), y_te)
    assert t > 0.95 * t0, (t, t0)
    assert r > 0.95 * r0, (r, r0)


def test_training_is_deterministic_per_seed(pose_data):
    y_tr, _ = pose_data
    x = torch.randn(len(y_tr), 8, generator=torch.Generator().manual_seed(3))
    p1 = predict(train_probe(x, y_tr, ProbeConfig(epochs=2), seed=5, progress=False), x)
    p2 = predict(train_probe(x, y_tr, ProbeConfig(epochs=2), seed=5, progress=False), x)
    p3 = predict(train_probe(x, y_tr, ProbeConfig(epochs=2), seed=6, progress=False), x)
    assert torch.equal(p1, p2)
    assert not torch.equal(p1, p3)


def test_pairs_are_all_ordered_pairs_of_distinct_views():
    idx = pair_indices(3)
    assert sorted(map(tuple, idx.tolist())) == [(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)]
    feats = torch.arange(2 * 3 * 2, dtype=torch.float32).reshape(2, 3, 2)
    poses = torch.eye(4).expand(2, 3, 4, 4)
    pairs = make_pairs(feats, poses)
    assert pairs["x"].shape == (12, 4)
    k = 7  # sample 1, pair (0, 2)
    s, a, b = pairs["sample"][k].item(), pairs["view_a"][k].item(), pairs["view_b"][k].item()
    assert torch.equal(pairs["x"][k], torch.cat([feats[s, a], feats[s, b]]))


@pytest.fixture(scope="module")
def views():
    return SyntheticViews(scenes=6, views=3, size=32, seed=0), SyntheticViews(scenes=3, views=3, size=32, seed=1)


def test_run_probe_keeps_encoder_frozen_writes_contract_and_resumes(tmp_path, views):
    enc = build_encoder("tiny", seed=0)
    enc.train()  # a caller's mode must come back unchanged
    before = {k: v.clone() for k, v in enc.state_dict().items()}
    cfg = ProbeConfig(epochs=3, batch_size=16)
    res = run_probe(enc, views, tmp_path / "p", seeds=2, cfg=cfg, name="tiny0", progress=False)
    after = enc.state_dict()
    assert before.keys() == after.keys() and all(torch.equal(before[k], after[k]) for k in before)
    assert all(p.grad is None for p in enc.parameters())
    assert enc.training
    on_disk = json.loads((tmp_path / "p" / "result.json").read_text())
    for key in ("encoder", "translation_error", "rotation_error_rad", "rotation_error_deg", "params", "environment"):
        assert key in on_disk
    assert len(on_disk["translation_error"]["per_seed"]) == 2
    assert on_disk["rotation_error_deg"]["mean"] == pytest.approx(np.rad2deg(on_disk["rotation_error_rad"]["mean"]))
    assert on_disk["params"]["val_pairs"] == 3 * 6 and on_disk["params"]["train_pairs"] == 6 * 6
    import pandas as pd
    pairs = pd.read_csv(tmp_path / "p" / "pairs.csv")
    assert len(pairs) == 2 * 18 and set(pairs["seed"]) == {0, 1}
    assert pairs["translation_error"].mean() == pytest.approx(on_disk["translation_error"]["mean"], rel=1e-5)
    # resume: finished seeds are not retrained; a third seed is added
    stamp = (tmp_path / "p" / "seeds" / "seed_0.json").stat().st_mtime_ns
    res3 = run_probe(enc, views, tmp_path / "p", seeds=3, cfg=cfg, name="tiny0", progress=False)
    assert (tmp_path / "p" / "seeds" / "seed_0.json").stat().st_mtime_ns == stamp
    assert res3["translation_error"]["per_seed"][:2] == res["translation_error"]["per_seed"]
    # changed parameters retrain instead of reusing stale seeds
    res_b = run_probe(enc, views, tmp_path / "p", seeds=1, cfg=ProbeConfig(epochs=4, batch_size=16), name="tiny0",
                      progress=False)
    assert res_b["params"]["probe"]["epochs"] == 4
    assert (tmp_path / "p" / "seeds" / "seed_0.json").stat().st_mtime_ns != stamp


def test_run_probes_compares_encoders_in_one_table(tmp_path, views):
    res = run_probes(["random:tiny", "random:tiny:1"], views, tmp_path / "cmp", seeds=1,
                     cfg=ProbeConfig(epochs=2, batch_size=16), progress=False)
    assert [r["encoder"] for r in res] == ["random:tiny", "random:tiny:1"]
    assert (tmp_path / "cmp" / "random_tiny" / "result.json").is_file()
    assert (tmp_path / "cmp" / "summary.csv").is_file()
    assert res[0]["params"]["encoder_sha256"] != res[1]["params"]["encoder_sha256"]
    table = format_table(res)
    assert list(table.columns) == ["random:tiny", "random:tiny:1", "mean predictor"]


def test_bad_input_fails_with_a_clear_message(tmp_path, views):
    not_ckpt = tmp_path / "notes.txt"
    not_ckpt.write_text("hello")
    with pytest.raises(ValueError, match="cannot be read as a torch file"):
        run_probe(str(not_ckpt), views, tmp_path / "x", progress=False)
    with pytest.raises(ValueError, match="neither a run folder"):
        run_probe(str(tmp_path / "missing_run"), views, tmp_path / "x", progress=False)
    single = (SyntheticViews(scenes=2, views=1, size=32), SyntheticViews(scenes=2, views=1, size=32, seed=1))
    with pytest.raises(ValueError, match="at least 2 views"):
        run_probe("random:tiny", single, tmp_path / "x", progress=False)
    with pytest.raises(ValueError, match="epochs=0"):
        ProbeConfig(epochs=0)
    with pytest.raises(ValueError, match="seeds=0"):
        run_probe("random:tiny", views, tmp_path / "x", seeds=0, progress=False)
    with pytest.raises(ValueError, match="pooling='max'"):
        run_probe("random:tiny", views, tmp_path / "x", pooling="max", progress=False)
    with pytest.raises(ValueError, match="does not exist"):
        run_probe("random:tiny", str(tmp_path / "no_data"), tmp_path / "x", progress=False)


def test_cli_reports_bad_input_and_exits_2(tmp_path, capsys):
    rc = cli_main(["--encoder", str(tmp_path / "nope"), "--data", str(tmp_path), "--out", str(tmp_path / "o"),
                   "--epochs", "0", "--quiet"])
    assert rc == 2
    assert "epochs=0" in capsys.readouterr().err


def test_smoke_sized_runs_with_very_few_steps_train(pose_data):
    y_tr, _ = pose_data
    for n, epochs in [(5, 1), (40, 3), (132, 5)]:  # 1, 3 and 10 optimiser steps
        x = torch.randn(n, 4, generator=torch.Generator().manual_seed(n))
        p = train_probe(x, y_tr[:n], ProbeConfig(epochs=epochs), seed=0, progress=False)
        assert torch.isfinite(predict(p, x)).all()


def test_feature_cache_is_keyed_by_weights_data_and_pooling(tmp_path, views):
    from spa_lite.probe.features import cached_features

    train, _ = views
    e0, e0b, e1 = build_encoder("tiny", seed=0), build_encoder("tiny", seed=0), build_encoder("tiny", seed=1)
    a = cached_features(e0, train, "d1", cache_dir=tmp_path, progress=False)
    # one encoder pass fills the cache of every pooling (cls, mean, grid2x2)
    assert a["features"].shape == (6, 3, 192) and len(list(tmp_path.glob("*.pt"))) == 3
    b = cached_features(e0b, train, "d1", cache_dir=tmp_path, progress=False)  # same weights, other object
    assert b["cache_key"] == a["cache_key"] and torch.equal(a["features"], b["features"])
    keys = {cached_features(e, train, d, pooling=p, cache_dir=tmp_path, progress=False)["cache_key"]
            for e, d, p in [(e1, "d1", "cls"), (e0, "d2", "cls"), (e0, "d1", "mean")]}
    assert len(keys | {a["cache_key"]}) == 4
    g = cached_features(e0, train, "d1", pooling="grid2x2", cache_dir=tmp_path, progress=False)
    assert g["features"].shape == (6, 3, 4 * 192) and torch.equal(g["cam2world"], a["cam2world"])
    # the cached file really is what is returned: tamper with it and the tampered values come back
    f = tmp_path / f"{a['cache_key']}.pt"
    blob = torch.load(f, weights_only=False)
    blob["features"] = blob["features"] + 1.0
    torch.save(blob, f)
    c = cached_features(e0, train, "d1", cache_dir=tmp_path, progress=False)
    assert torch.allclose(c["features"], a["features"] + 1.0)
    # mean pooling is the mean of the patch tokens
    m = cached_features(e0, train, "d1", pooling="mean", cache_dir=None, progress=False)
    expect = e0.eval().forward_features(train[0]["rgb"])["patch_tokens"].mean(1)
    torch.testing.assert_close(m["features"][0], expect)


def test_read_results_and_pairs_find_every_encoder(tmp_path, views):
    from spa_lite.probe.run import read_pairs, read_results

    run_probes(["random:tiny", "random:tiny:2"], views, tmp_path / "o", seeds=1,
               cfg=ProbeConfig(epochs=1, batch_size=16), progress=False)
    assert [r["encoder"] for r in read_results(tmp_path / "o")] == ["random:tiny", "random:tiny:2"]
    assert set(read_pairs(tmp_path / "o")) == {"random:tiny", "random:tiny:2"}
    with pytest.raises(ValueError, match="no probe result"):
        read_results(tmp_path)


def test_display_names_are_short():
    from spa_lite.probe.run import display_name

    assert display_name("random:tiny:1") == "random:tiny:1"
    assert display_name("/work/x/runs/spa_tiny") == "spa_tiny"
    assert display_name("/work/x/runs/spa_tiny/checkpoint.pt") == "spa_tiny"
    # notebook 01 writes its run to <out_dir>/run: the label is the out_dir's name
    assert display_name("/work/results/study/01_pretrain_spa/run") == "01_pretrain_spa"
    assert display_name("/work/results/study/01_pretrain_spa/run/checkpoint.pt") == "01_pretrain_spa"
