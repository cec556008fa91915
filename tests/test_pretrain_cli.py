"""`python -m spa_lite.pretrain`: flags generated from every config field, routing, bad input."""
import subprocess
import sys

import pytest
import torch

from spa_lite.pretrain import build_parser, main, resolve_configs, run
from spa_lite.train.synthetic import SyntheticRooms


def _parse(*argv):
    return vars(build_parser().parse_args(list(argv)))


def test_every_config_field_is_a_flag():
    import dataclasses

    from spa_lite.model.encoder import EncoderConfig
    from spa_lite.model.mae import MAEConfig
    from spa_lite.train.config import TrainConfig

    helptext = build_parser().format_help()
    for cls in (EncoderConfig, MAEConfig, TrainConfig):
        for f in dataclasses.fields(cls):
            assert "--" + f.name.replace("_", "-") in helptext, f.name


def test_parsing_types_bools_literals_optionals():
    a = _parse("--method", "mae", "--mask-ratio", "0.75", "--no-norm-pix-loss", "--augment", "none",
               "--layer-decay", "none", "--steps", "12", "--bf16")
    assert a["mask_ratio"] == 0.75 and a["norm_pix_loss"] is False and a["augment"] == "none"
    assert a["layer_decay"] is None and a["steps"] == 12 and a["bf16"] is True
    assert "lr" not in a  # untouched fields stay with the preset
    assert _parse("--layer-decay", "0.8")["layer_decay"] == 0.8
    assert _parse("--norm-pix-loss")["norm_pix_loss"] is True
    with pytest.raises(SystemExit):
        _parse("--augment", "mixup")  # Literal choices are enforced
    with pytest.raises(SystemExit):
        _parse("--preset", "vit-xxl")
    with pytest.raises(SystemExit):
        _parse("--no-such-flag", "1")


def test_routing_shared_fields_and_presets():
    c = resolve_configs("mae", "tiny", mask_ratio=0.75, decoder_depth=3, lr=5e-4)
    assert c["encoder"].mask_ratio == 0.75 and c["model"].mask_ratio == 0.75  # shared field set in both
    assert c["model"].decoder_depth == 3 and c["train"].lr == 5e-4
    b = resolve_configs("mae", "vit-b")
    assert b["encoder"].embed_dim == 768 and b["model"].decoder_embed_dim == 512 and b["train"].grad_accum == 8
    with pytest.raises(ValueError, match="unknown config key 'mask_ration'"):
        resolve_configs("mae", "tiny", mask_ration=0.5)
    with pytest.raises(ValueError, match="decoder_depth.*applies to method.*mae.*not 'random'"):
        resolve_configs("random", "tiny", decoder_depth=2)
    with pytest.raises(ValueError, match="method='byol'"):
        resolve_configs("byol", "tiny")


@pytest.mark.parametrize("argv,match", [
    (["--mask-ratio", "1.0"], "mask_ratio=1.0"),
    (["--mask-ratio", "-0.1"], "mask_ratio=-0.1"),
    (["--lr", "-1"], "lr=-1"),
    (["--img-size", "60"], "img_size=60"),
    (["--data", "/nonexistent/folder"], "data='/nonexistent/folder' is not a dataset folder"),
])
def test_bad_input_fails_at_once(argv, match, capsys, tmp_path):
    rc = main(["--method", "mae", "--out", str(tmp_path / "r"), "--data", str(tmp_path), *argv])
    assert rc == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "r" / "checkpoint.pt").exists()


def test_empty_folder_is_not_a_dataset(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["--method", "mae", "--data", str(tmp_path / "empty"), "--out", str(tmp_path / "r")]) == 2
    assert "is not a dataset folder" in capsys.readouterr().err


def test_cli_end_to_end_random(tmp_path):
    out = tmp_path / "rand"
    r = subprocess.run([sys.executable, "-m", "spa_lite.pretrain", "--method", "random", "--preset", "tiny",
                        "--seed", "2", "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == str(out) and (out / "checkpoint.pt").is_file()


spa = pytest.importorskip("spa_lite.model.spa")


def test_spa_flags_and_bad_spa_input(capsys, tmp_path):
    a = _parse("--method", "spa", "--no-depth-loss", "--lambda-color", "5", "--rays-per-view", "64")
    assert a["depth_loss"] is False and a["lambda_color"] == 5.0 and a["rays_per_view"] == 64
    big = resolve_configs("spa", "vit-b")
    assert big["encoder"].embed_dim == 768 and (big["model"].grid_x, big["model"].grid_z) == (128, 32)
    assert big["model"].rays_per_view == 512 and big["model"].n_samples == 72  # paper sizes
    c = resolve_configs("spa", "tiny", mask_ratio=0.25, depth_loss=False)
    assert c["model"].mask_ratio == 0.25 and c["encoder"].mask_ratio == 0.25 and c["model"].depth_loss is False
    for argv, match in [(["--lambda-depth", "-1"], "lambda_depth"),
                        (["--no-color-loss", "--no-depth-loss", "--no-semantic-loss"], "loss"),
                        (["--mask-ratio", "1"], "mask_ratio")]:
        assert main(["--method", "spa", "--data", str(tmp_path), "--out", str(tmp_path / "r"), *argv]) == 2
        assert match in capsys.readouterr().err


def test_spa_short_run_on_fixed_batch_lowers_every_enabled_loss(tmp_path):
    import pandas as pd

    one = SyntheticRooms(scenes=1, views=2, size=32, seed=0)
    out = run("spa", "tiny", data=one, out=tmp_path / "spa", steps=20, batch_size=1, lr=2e-3, img_size=32,
              augment="none", rays_per_view=128, n_samples=32, n_importance=8, progress=False, ckpt_every=20,
              semantic_loss=False)
    df = pd.read_csv(out / "metrics.csv")
    for col in ("loss", "loss/color", "loss/depth"):
        assert df[col].iloc[-5:].mean() < df[col].iloc[:5].mean(), col
    assert "loss/semantic" not in df.columns or df["loss/semantic"].abs().max() == 0


def test_init_from_starts_the_encoder_at_another_runs_ema_weights(tmp_path):
    import spa_lite
    from spa_lite.pretrain import build_model, resolve_configs
    from spa_lite.utils.io import read_json

    data = SyntheticRooms(scenes=2, views=2, size=32, seed=0)
    mae = run("mae", "tiny", data=data, out=tmp_path / "mae", steps=3, batch_size=1, img_size=32, progress=False)
    cfgs = resolve_configs("spa", "tiny", img_size=32, init_from=str(mae), grid_x=8, grid_y=8, grid_z=4)
    model = build_model("spa", cfgs)
    src = spa_lite.load_encoder(mae).state_dict()
    assert all(torch.equal(model.encoder.state_dict()[k], v) for k, v in src.items())
    assert all(p.requires_grad for p in model.encoder.parameters())  # trained further, not frozen
    out = run("spa", "tiny", data=data, out=tmp_path / "spa", steps=1, batch_size=1, img_size=32, progress=False,
              init_from=str(mae), layer_decay=0.8, grid_x=8, grid_y=8, grid_z=4, rays_per_view=32, n_samples=8,
              n_importance=4, bounds_mode="cameras")
    cfg = read_json(out / "config.json")
    assert cfg["train"]["init_from"] == str(mae) and len(cfg["init_from_sha256"]) == 64
    stats = cfg["model"]["depth_stats"]  # the leak-free box's per-family depths from the training split
    assert set(stats) == {"synthetic_room"} and 0 < stats["synthetic_room"][0] < stats["synthetic_room"][1]
    with pytest.raises(ValueError, match="init_from"):
        build_model("spa", resolve_configs("spa", "tiny", img_size=32, init_from=str(mae), embed_dim=96))
