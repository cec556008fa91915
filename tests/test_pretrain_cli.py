"""`python -m spa_lite.pretrain`: one config tree (spa_lite.configs) parsed by tyro, presets of whole trees,
overrides by dotted path or unique name, old layouts migrated, bad input refused before any work."""
import dataclasses
import json
import re
import subprocess
import sys

import pytest
import torch

from spa_lite.configs import PRESETS, PretrainConfig, from_run_config, make_config, to_dict
from spa_lite.pretrain import build_model, main, run
from spa_lite.train.synthetic import SyntheticRooms
from spa_lite.utils.config import leaf_paths


def _text(s: str) -> str:
    """tyro's boxed message as one line (box characters and line breaks removed)."""
    return re.sub(r"\s+", " ", re.sub(r"[│╭╮╰╯─]", " ", s))


def _printed(capsys, *argv) -> dict:
    assert main([*argv, "--print-config"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("tree", ["spa-tiny", "mae-vit-b"])
def test_every_leaf_of_the_tree_is_a_namespaced_flag(tree, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "250")
    assert main([tree, "--help"]) == 0
    helptext = capsys.readouterr().out
    for path in leaf_paths(PRESETS[tree]):
        assert "--" + path.replace("_", "-") in helptext, path
    assert "--depth-loss " not in helptext and "--mask-ratio " not in helptext  # no flat copies


def test_print_config_shows_the_resolved_tree_with_overrides(capsys):
    c = _printed(capsys, "mae-tiny", "--model.mask-ratio", "0.75", "--model.no-norm-pix-loss", "--train.augment",
                 "none", "--train.layer-decay", "None", "--train.steps", "12", "--train.bf16")
    assert c["method"] == "mae" and c["model"]["mask_ratio"] == 0.75 and c["model"]["norm_pix_loss"] is False
    assert c["train"]["augment"] == "none" and c["train"]["layer_decay"] is None and c["train"]["steps"] == 12
    assert c["train"]["bf16"] is True and c["train"]["lr"] == PRESETS["mae-tiny"].train.lr  # untouched: the preset's
    assert "mask_ratio" not in c["encoder"]  # declared once, in the method's config
    s = _printed(capsys, "spa-vit-b", "--model.loss.no-depth-loss", "--model.render.n-samples", "40")
    assert s["model"]["loss"]["depth_loss"] is False and s["model"]["render"]["n_samples"] == 40
    assert (s["model"]["grid_x"], s["model"]["grid_z"], s["model"]["render"]["n_importance"]) == (128, 32, 24)
    assert s["encoder"]["embed_dim"] == 768 and s["train"]["grad_accum"] == 8
    assert _printed(capsys, "random-tiny")["model"] is None


@pytest.mark.parametrize("argv,match", [
    (["spa-tiny", "--depth-loss"], "--model.loss.depth-loss"),  # an old flat flag: the new one is suggested
    (["spa-tiny", "--model.loss.lambda-colour", "3"], "--model.loss.lambda-color"),
    (["mae-tiny", "--train.augment", "mixup"], "mixup"),  # Literal choices enforced
    (["spa-tiny", "--model.mask-ratio", "1.0"], "mask_ratio=1.0 is out of range"),  # __post_init__ checks run
    (["mae-tiny", "--model.mask-ratio", "-0.1"], "mask_ratio=-0.1"),
    (["mae-tiny", "--train.lr", "-1"], "lr=-1"),
    (["mae-tiny", "--encoder.img-size", "60"], "img_size=60"),
    (["spa-tiny", "--model.loss.no-color-loss", "--model.loss.no-depth-loss", "--model.loss.no-semantic-loss"],
     "at least one rendering loss must be on"),
    (["spa-vit-xxl"], "spa-vit-b"),
    (["--method", "mae", "--preset", "tiny"], "name the preset tree first"),
])
def test_bad_flags_fail_at_once_naming_the_fix(argv, match, capsys, tmp_path):
    assert main([*argv, "--out", str(tmp_path / "r"), "--data", str(tmp_path)]) == 2
    assert match in _text(capsys.readouterr().err)
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("argv,match", [
    (["--data", "/nonexistent/folder"], "data='/nonexistent/folder' is not a dataset folder"),
])
def test_bad_data_fails_before_training(argv, match, capsys, tmp_path):
    assert main(["mae-tiny", "--out", str(tmp_path / "r"), *argv]) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "r" / "checkpoint.pt").exists()


def test_empty_folder_is_not_a_dataset(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["mae-tiny", "--data", str(tmp_path / "empty"), "--out", str(tmp_path / "r")]) == 2
    assert "is not a dataset folder" in capsys.readouterr().err


def test_make_config_routes_paths_and_unique_names_and_names_the_owner():
    c = make_config("mae", "tiny", {"mask_ratio": 0.75, "model.decoder_depth": 3, "lr": 5e-4})
    assert c.model.mask_ratio == 0.75 and c.model.decoder_depth == 3 and c.train.lr == 5e-4
    assert c.method == "mae" and PRESETS["mae-tiny"].model.mask_ratio == 0.5  # the preset is not mutated
    s = make_config("spa", "tiny", {"depth_loss": False, "model.render.n_samples": 12, "snapshot_steps": [5, 2]})
    assert s.model.loss.depth_loss is False and s.model.render.n_samples == 12 and s.train.snapshot_steps == (2, 5)
    with pytest.raises(ValueError, match="unknown config key 'mask_ration'.*did you mean.*mask_ratio"):
        make_config("mae", "tiny", {"mask_ration": 0.5})
    with pytest.raises(ValueError, match="decoder_depth.*applies to method.*mae.*not 'random'"):
        make_config("random", "tiny", {"decoder_depth": 2})
    with pytest.raises(ValueError, match="depth_loss.*applies to method.*spa.*not 'mae'"):
        make_config("mae", "tiny", {"model.loss.depth_loss": False})
    with pytest.raises(ValueError, match="method='byol'"):
        make_config("byol", "tiny")
    with pytest.raises(ValueError, match="lambda_depth=-1"):
        make_config("spa", "tiny", {"lambda_depth": -1})
    assert make_config("random", "tiny", {"steps": 0}).train.steps == PRESETS["random-tiny"].train.steps


def test_presets_are_whole_trees_and_survive_the_json_round_trip():
    assert set(PRESETS) == {f"{m}-{s}" for m in ("spa", "mae", "random", "sup") for s in ("tiny", "small", "vit-b", "vit-l")}
    for name, cfg in PRESETS.items():
        assert cfg.method == name.split("-")[0]
        assert from_run_config(json.loads(json.dumps(to_dict(cfg)))) == cfg, name
    big = PRESETS["spa-vit-b"]
    assert (big.model.grid_x, big.model.grid_z, big.model.rays_per_view, big.model.render.n_samples) == (128, 32, 512, 72)
    assert PRESETS["spa-small"].model == PRESETS["spa-tiny"].model  # small keeps the CPU volume
    with pytest.raises(ValueError, match="model=.*must be an SPAConfig"):
        PretrainConfig(model="spa")


def test_the_flat_layout_of_older_runs_and_the_shipped_cards_is_migrated():
    from spa_lite.zoo import read_card

    card = read_card("spa-tiny-maeinit-2k")["config"]  # written before the tree: flat SPA fields, encoder mask_ratio
    assert "depth_loss" in card["model"] and "mask_ratio" in card["encoder"]
    cfg = from_run_config(card)
    assert cfg.method == "spa" and cfg.model.loss.depth_loss is card["model"]["depth_loss"]
    assert cfg.model.render.n_samples == card["model"]["n_samples"] and cfg.model.mask_ratio == card["model"]["mask_ratio"]
    assert cfg.train.layer_decay == 0.8 and cfg.train.init_from == card["train"]["init_from"]
    mae = from_run_config(read_card("mae-tiny-5k")["config"])  # mask_ratio null deferred to the encoder's 0.5
    assert mae.model.mask_ratio == 0.5
    old = dict(card, model={**card["model"], "mask_ratio": None, "no_such_field": 1})
    with pytest.raises(ValueError, match="no_such_field"):
        from_run_config(old)


def test_cli_end_to_end_random(tmp_path):
    out = tmp_path / "rand"
    r = subprocess.run([sys.executable, "-m", "spa_lite.pretrain", "random-tiny", "--train.seed", "2",
                        "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == str(out) and (out / "checkpoint.pt").is_file()
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["method"] == "random" and cfg["preset"] == "tiny" and cfg["train"]["seed"] == 2


def test_spa_short_run_on_fixed_batch_lowers_every_enabled_loss(tmp_path):
    import pandas as pd

    one = SyntheticRooms(scenes=1, views=2, size=32, seed=0)
    out = run("spa", "tiny", data=one, out=tmp_path / "spa", steps=20, batch_size=1, lr=2e-3, img_size=32,
              augment="none", rays_per_view=128, progress=False, ckpt_every=20,
              **{"model.render.n_samples": 32, "model.render.n_importance": 8, "model.loss.semantic_loss": False})
    df = pd.read_csv(out / "metrics.csv")
    for col in ("loss", "loss/color", "loss/depth"):
        assert df[col].iloc[-5:].mean() < df[col].iloc[:5].mean(), col
    assert "loss/semantic" not in df.columns or df["loss/semantic"].abs().max() == 0
    saved = json.loads((out / "config.json").read_text())
    assert saved["model"]["loss"]["semantic_loss"] is False and saved["model"]["render"]["n_samples"] == 32
    assert from_run_config(saved).model.render.n_importance == 8


def test_init_from_starts_the_encoder_at_another_runs_ema_weights(tmp_path):
    import spa_lite
    from spa_lite.utils.io import read_json

    data = SyntheticRooms(scenes=2, views=2, size=32, seed=0)
    mae = run("mae", "tiny", data=data, out=tmp_path / "mae", steps=3, batch_size=1, img_size=32, progress=False)
    cfg = make_config("spa", "tiny", dict(img_size=32, init_from=str(mae), grid_x=8, grid_y=8, grid_z=4))
    model = build_model(cfg)
    src = spa_lite.load_encoder(mae).state_dict()
    assert all(torch.equal(model.encoder.state_dict()[k], v) for k, v in src.items())
    assert all(p.requires_grad for p in model.encoder.parameters())  # trained further, not frozen
    out = run("spa", "tiny", data=data, out=tmp_path / "spa", steps=1, batch_size=1, img_size=32, progress=False,
              init_from=str(mae), layer_decay=0.8, grid_x=8, grid_y=8, grid_z=4, rays_per_view=32, n_samples=8,
              n_importance=4, bounds_mode="cameras")
    saved = read_json(out / "config.json")
    assert saved["train"]["init_from"] == str(mae) and len(saved["init_from_sha256"]) == 64
    stats = saved["model"]["depth_stats"]  # the leak-free box's per-family depths from the training split
    assert set(stats) == {"synthetic_room"} and 0 < stats["synthetic_room"][0] < stats["synthetic_room"][1]
    with pytest.raises(ValueError, match="init_from"):
        build_model(dataclasses.replace(cfg, encoder=dataclasses.replace(cfg.encoder, embed_dim=96)))


def test_resume_compares_the_tree_leaf_by_leaf(tmp_path):
    from spa_lite.train.loop import config_differences

    a = {"method": "spa", **{k: v for k, v in to_dict(PRESETS["spa-tiny"]).items() if k != "method"}}
    b = json.loads(json.dumps(a))
    b["model"]["loss"]["lambda_color"] = 3.0
    b["train"]["ckpt_every"] = 7  # operational: not a difference
    assert config_differences(a, b) == ["model.loss.lambda_color"]
