"""Shipped encoders (spa_lite.zoo): release a snapshot as float16 with its card, load it by name with
its sha256 checked, and reproduce the recorded features; every shipped release passes the same check."""
import json

import pytest
import torch

import spa_lite
from spa_lite import zoo
from spa_lite.pretrain import run
from spa_lite.train.synthetic import SyntheticRooms

DATA = SyntheticRooms(scenes=3, views=2, size=32, seed=0)
KW = dict(img_size=32, batch_size=2, ckpt_every=2, lr=2e-3, steps=4, progress=False)


@pytest.fixture(scope="module")
def released(tmp_path_factory):
    root = tmp_path_factory.mktemp("zoo")
    out = run("mae", "tiny", data=DATA, out=root / "runs" / "mae-tiny", snapshot_steps=[2], **KW)
    dest = root / "encoders"
    zoo.make_reference_images(DATA, dest, samples=2)
    path = zoo.release("mae-tiny", 2, root=root, dest=dest, run=out, progress=False)
    return dest, path, out


def test_release_card_and_loading_by_name(released, monkeypatch):
    dest, path, out = released
    assert path.name == "mae-tiny-2"
    card = json.loads((path / zoo.CARD_FILE).read_text())
    assert card["step"] == 2 and card["method"] == "mae" and card["dtype"] == "float16"
    assert card["sha256"] == zoo.sha256_file(path / zoo.ENCODER_FILE)
    assert card["cpu_hours"] > 0 and card["config"]["train"]["steps"] == 4
    monkeypatch.setenv("SPA_LITE_ZOO", str(dest))
    assert zoo.list_releases() == ["mae-tiny-2"]
    enc = spa_lite.load_encoder("zoo:mae-tiny-2")
    snap = torch.load(out / "snapshots" / "step_000002" / "checkpoint.pt", weights_only=False)["encoder_ema"]
    for k, v in enc.state_dict().items():  # the float16 rounding of the snapshot's EMA weights, nothing else
        assert torch.equal(v, snap[k].half().float() if snap[k].is_floating_point() else snap[k]), k
    agree = zoo.verify_release("mae-tiny-2")
    assert agree["vs_fp16_max_abs"] == 0.0
    assert 0 < agree["vs_fp32_rel_l2"] < 1e-2  # float16 weights move features by < 1 %
    assert zoo.main(["verify"]) == 0


def test_a_corrupt_or_unknown_release_is_refused(released, tmp_path, monkeypatch):
    import shutil

    dest, path, out = released
    copy = tmp_path / "encoders"
    shutil.copytree(dest, copy)
    monkeypatch.setenv("SPA_LITE_ZOO", str(copy))
    with pytest.raises(ValueError, match=r"zoo:nope.*allowed: \['mae-tiny-2'\]"):
        spa_lite.load_encoder("zoo:nope")
    f = copy / "mae-tiny-2" / zoo.ENCODER_FILE
    raw = bytearray(f.read_bytes())
    raw[len(raw) // 2] ^= 0xFF  # one corrupted byte
    f.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="sha256"):
        spa_lite.load_encoder("zoo:mae-tiny-2")
    with pytest.raises(ValueError, match="step=3: no snapshot"):
        zoo.release("mae-tiny", 3, dest=copy, run=out)
    with pytest.raises(ValueError, match="recipe='nope'"):
        zoo.train_recipe("nope")


@pytest.mark.parametrize("name", zoo.list_releases())
def test_every_shipped_release_loads_and_reproduces_its_features(name):
    card = zoo.read_card(name)
    agree = zoo.verify_release(name)  # sha256 checked on load
    assert agree["vs_fp16_max_abs"] <= 1e-4, agree
    assert agree["vs_fp32_rel_l2"] < 1e-2, agree
    assert card["fp16_vs_fp32"]["rel_l2"] < 1e-2
    assert card["heldout"] is not None, "a shipped release carries its held-out report"
    assert "trained" in card["heldout"]["summary"]["variants"]
