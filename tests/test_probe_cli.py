"""`python -m spa_lite.probe` end to end on a real (tiny) generated dataset and a checkpoint file."""
import dataclasses
import json

import pandas as pd
import pytest
import torch

from spa_lite.model.encoder import build_encoder
from spa_lite.probe.__main__ import main
from spa_lite.probe.features import encoder_fingerprint


@pytest.fixture(scope="module")
def objects_data(tmp_path_factory):
    from spa_lite.data import build_dataset

    return build_dataset(family="objects", scenes=4, views=3, size=64, seed=11, progress=False,
                         out=tmp_path_factory.mktemp("data") / "objects")


def test_cli_on_a_checkpoint_and_a_random_encoder(objects_data, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SPA_LITE_DATA", str(tmp_path / "data_root"))  # the feature cache goes here
    enc = build_encoder("tiny", seed=0)
    ckpt = tmp_path / "run" / "checkpoint.pt"
    ckpt.parent.mkdir()
    torch.save({"encoder_config": dataclasses.asdict(enc.config), "encoder": enc.state_dict()}, ckpt)
    out = tmp_path / "out"
    rc = main(["--encoder", str(ckpt.parent), "--encoder", "random:tiny:3", "--data", str(objects_data),
               "--seeds", "2", "--epochs", "2", "--out", str(out), "--quiet"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "trans. ×10⁻² held-out" in printed and ("no difference resolved" in printed or "better than" in printed)
    res = json.loads((out / ckpt.parent.as_posix().strip("/").replace("/", "_") / "result.json").read_text())
    assert res["params"]["views"] == 3 and res["params"]["val_samples"] == 1
    assert res["params"]["val_pairs"] == 6 and res["params"]["train_pairs"] == 3 * 6
    # the checkpoint holds the weights of random:tiny (seed 0): same identity, so the same feature cache
    assert res["params"]["encoder_sha256"] == encoder_fingerprint(build_encoder("tiny", seed=0))
    # 2 encoders × 2 splits × 3 poolings (one encoder pass caches every pooling)
    assert len(list((tmp_path / "data_root" / "cache" / "probe_features").glob("*.pt"))) == 2 * 2 * 3
    assert res["params"]["data_family"] == "objects" and res["params"]["data_params"]["scenes"] == 4
    assert res["params"]["split"] == {"train_scenes": 2, "val_scenes": 1, "heldout_scenes": 1,
                                      "train_pairs": 12, "val_pairs": 6, "heldout_pairs": 6}
    assert res["interval"]["translation_error"]["n_units"] == 1
    summary = pd.read_csv(out / "summary.csv")
    assert set(summary["n_seeds"]) == {2} and summary["encoder"].nunique() == 2
    # one encoder: the contract layout OUT/result.json + OUT/pairs.csv
    rc = main(["--encoder", "random:tiny", "--data", str(objects_data), "--seeds", "1", "--epochs", "1",
               "--out", str(tmp_path / "one"), "--quiet", "--pooling", "mean"])
    assert rc == 0 and (tmp_path / "one" / "result.json").is_file() and (tmp_path / "one" / "pairs.csv").is_file()
    assert json.loads((tmp_path / "one" / "result.json").read_text())["params"]["pooling"] == "mean"


def test_cli_runs_controls_and_several_poolings_in_one_table(objects_data, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SPA_LITE_DATA", str(tmp_path / "data_root"))
    out = tmp_path / "multi"
    rc = main(["--encoder", "random:tiny", "--pooling", "cls,grid2x2", "--controls", "constant,pose:0.3",
               "--data", str(objects_data), "--seeds", "1", "--epochs", "1", "--out", str(out), "--quiet",
               "--protocol", "paper", "--n-boot", "200"])
    assert rc == 0
    printed = capsys.readouterr().out
    for row in ("best constant", "true pose + noise σ=0.3", "random:tiny [grid2x2]"):
        assert row in printed
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["control_constant", "control_pose_0.3",
                                                                   "random_tiny", "random_tiny__grid2x2"]
    res = json.loads((out / "random_tiny__grid2x2" / "result.json").read_text())
    assert res["params"]["protocol"] == "paper" and res["params"]["split"]["val_scenes"] == 0
    assert main(["--encoder", "random:tiny", "--data", str(objects_data), "--out", str(out), "--protocol", "x",
                 "--quiet"]) == 2
    assert "protocol='x' is not allowed" in capsys.readouterr().err


def test_a_relative_or_absolute_data_path_resumes_the_same_seeds(objects_data, tmp_path, monkeypatch):
    from spa_lite.probe import ProbeConfig, run_probe

    monkeypatch.setenv("SPA_LITE_DATA", str(tmp_path / "data_root"))
    cfg = ProbeConfig(epochs=1, batch_size=8)
    first = run_probe("control:pose:0.1", str(objects_data), tmp_path / "o", seeds=1, cfg=cfg, progress=False)
    stamp = (tmp_path / "o" / "seeds" / "seed_0.json").stat().st_mtime_ns
    monkeypatch.chdir(objects_data.parent)
    again = run_probe("control:pose:0.1", objects_data.name, tmp_path / "o", seeds=1, cfg=cfg, progress=False)
    assert (tmp_path / "o" / "seeds" / "seed_0.json").stat().st_mtime_ns == stamp  # not retrained
    assert again["translation_error"] == first["translation_error"] and again["params"]["data"] == objects_data.name
    other = run_probe("control:pose:0.1", objects_data.name, tmp_path / "o", seeds=1, cfg=ProbeConfig(epochs=2, batch_size=8),
                      progress=False)
    assert other["params"]["probe"]["epochs"] == 2 and (tmp_path / "o" / "seeds" / "seed_0.json").stat().st_mtime_ns != stamp
