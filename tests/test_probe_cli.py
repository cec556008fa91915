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
    assert "Rot. (deg)" in capsys.readouterr().out
    res = json.loads((out / ckpt.parent.as_posix().strip("/").replace("/", "_") / "result.json").read_text())
    assert res["params"]["views"] == 3 and res["params"]["val_samples"] == 1
    assert res["params"]["val_pairs"] == 6 and res["params"]["train_pairs"] == 3 * 6
    # the checkpoint holds the weights of random:tiny (seed 0): same identity, so the same feature cache
    assert res["params"]["encoder_sha256"] == encoder_fingerprint(build_encoder("tiny", seed=0))
    assert len(list((tmp_path / "data_root" / "cache" / "probe_features").glob("*.pt"))) == 2 * 2  # 2 enc × 2 splits
    summary = pd.read_csv(out / "summary.csv")
    assert set(summary["n_seeds"]) == {2} and summary["encoder"].nunique() == 2
    # one encoder: the contract layout OUT/result.json + OUT/pairs.csv
    rc = main(["--encoder", "random:tiny", "--data", str(objects_data), "--seeds", "1", "--epochs", "1",
               "--out", str(tmp_path / "one"), "--quiet", "--pooling", "mean"])
    assert rc == 0 and (tmp_path / "one" / "result.json").is_file() and (tmp_path / "one" / "pairs.csv").is_file()
    assert json.loads((tmp_path / "one" / "result.json").read_text())["params"]["pooling"] == "mean"
