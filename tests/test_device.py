"""Every stage takes a device argument and, given "cpu", computes exactly the numbers it computes
without one (pre-training, the pose probe, behaviour cloning with rollouts); a bad device or CUDA
without CUDA fails naming the parameter. The CUDA path itself is exercised by scripts/gpu_smoke.sh."""
import json
import os

import pandas as pd
import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")

from spa_lite.train.synthetic import SyntheticRooms  # noqa: E402
from spa_lite.utils.device import resolve_device  # noqa: E402

NO_CUDA = not torch.cuda.is_available()
TIME_COLUMNS = ("wall", "cpu", "time", "seconds", "elapsed", "_s")


def _numbers(metrics: pd.DataFrame) -> pd.DataFrame:
    return metrics[[c for c in metrics.columns if not any(t in c for t in TIME_COLUMNS)]]


def test_resolve_device_names_the_parameter_and_the_choices():
    assert resolve_device(None) is None
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto") == torch.device("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(ValueError, match=r"device='gpu' is not allowed; choose one of \['auto', 'cpu', 'cuda'\]"):
        resolve_device("gpu")
    if NO_CUDA:
        with pytest.raises(ValueError, match="device='cuda' was asked for but CUDA is not available.*'cpu' or 'auto'"):
            resolve_device("cuda")


def test_pretrain_on_an_explicit_cpu_device_gives_the_same_run(tmp_path):
    from spa_lite.pretrain import run

    data = SyntheticRooms(scenes=2, views=2, size=32, seed=0)
    kw = dict(data=data, steps=2, batch_size=1, img_size=32, progress=False)
    plain = run("spa", "tiny", out=tmp_path / "plain", **kw)
    cpu = run("spa", "tiny", out=tmp_path / "cpu", device="cpu", **kw)
    a, b = (pd.read_csv(p / "metrics.csv") for p in (plain, cpu))
    assert len(a) == 2 and "loss" in a.columns
    pd.testing.assert_frame_equal(_numbers(a), _numbers(b))
    sa, sb = (torch.load(p / "checkpoint.pt", weights_only=False)["model"] for p in (plain, cpu))
    assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
    assert json.loads((cpu / "config.json").read_text())["train"]["device"] == "cpu"
    with pytest.raises(ValueError, match="device='gpu' is not allowed"):
        run("spa", "tiny", out=tmp_path / "bad", device="gpu", **kw)
    if NO_CUDA:
        with pytest.raises(ValueError, match="device='cuda'.*CUDA is not available"):
            run("spa", "tiny", out=tmp_path / "bad", device="cuda", **kw)


def test_probe_cli_on_an_explicit_cpu_device_gives_the_same_numbers(tmp_path, capsys, monkeypatch):
    from spa_lite.probe import ProbeConfig, run_probe
    from spa_lite.probe.__main__ import main

    monkeypatch.setenv("SPA_LITE_DATA", str(tmp_path / "data_root"))
    train, held = SyntheticRooms(scenes=4, views=3, size=32, seed=0), SyntheticRooms(scenes=2, views=3, size=32, seed=1)
    cfg = ProbeConfig(epochs=2, batch_size=8)
    kw = dict(seeds=1, cfg=cfg, progress=False, n_boot=200, image_size=32)
    plain = run_probe("random:tiny", (train, held), tmp_path / "plain", **kw)
    cpu = run_probe("random:tiny", (train, held), tmp_path / "cpu", device="cpu", **kw)
    for m in ("translation_error", "rotation_error_deg"):
        assert plain[m]["per_seed"] == cpu[m]["per_seed"] and plain["interval"][m] == cpu["interval"][m]
    assert cpu["params"]["device"] == "cpu"
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "plain" / "pairs.csv"), pd.read_csv(tmp_path / "cpu" / "pairs.csv"))
    # a module the caller passes stays where it was
    from spa_lite import load_encoder

    enc = load_encoder("random:tiny")
    run_probe(enc, (train, held), tmp_path / "module", device="cpu", **kw)
    assert next(enc.parameters()).device.type == "cpu"
    # the CLI flag reaches run_probe; a bad value is refused before anything runs
    from spa_lite.data import build_dataset

    data = build_dataset(family="objects", scenes=4, views=3, size=64, seed=11, progress=False, out=tmp_path / "objects")
    args = ["--encoder", "random:tiny", "--data", str(data), "--seeds", "1", "--epochs", "1", "--quiet", "--n-boot", "200"]
    assert main([*args, "--out", str(tmp_path / "cli"), "--device", "cpu"]) == 0
    lib = run_probe("random:tiny", str(data), tmp_path / "lib", seeds=1, cfg=ProbeConfig(epochs=1), n_boot=200,
                    progress=False)
    cli = json.loads((tmp_path / "cli" / "result.json").read_text())
    assert cli["translation_error"] == lib["translation_error"] and cli["params"]["device"] == "cpu"
    capsys.readouterr()
    assert main([*args, "--out", str(tmp_path / "never"), "--device", "tpu"]) == 2
    assert "device='tpu' is not allowed; choose one of ['auto', 'cpu', 'cuda']" in capsys.readouterr().err
    assert not (tmp_path / "never").exists()
    if NO_CUDA:
        assert main([*args, "--out", str(tmp_path / "never"), "--device", "cuda"]) == 2
        assert "device='cuda' was asked for but CUDA is not available" in capsys.readouterr().err


def test_embodied_cli_on_an_explicit_cpu_device_gives_the_same_numbers(tmp_path, capsys):
    from spa_lite.embodied.__main__ import main
    from spa_lite.embodied.runner import EmbodiedConfig, run_embodied

    # the smallest pixel setting with expert successes (tests/test_embodied_paired.py)
    tiny = dict(tasks="reach", demos=1, episodes=1, seeds=[100], epochs=1, horizon=60, workers=1, size=32)
    demos = tmp_path / "demos"
    run_embodied(EmbodiedConfig(encoder="random:tiny", **tiny), tmp_path / "plain", demo_root=demos, progress=False)
    argv = ["--encoder", "random:tiny", "--budget", "smoke", "--no-ceiling", "--tasks", "reach", "--demos", "1",
            "--episodes", "1", "--seeds", "100", "--epochs", "1", "--horizon", "60", "--workers", "1", "--size", "32",
            "--demo-root", str(demos), "--n-boot", "200"]
    assert main([*argv, "--out", str(tmp_path / "cli"), "--device", "cpu"]) == 0
    a = json.loads((tmp_path / "plain" / "pairs" / "reach__seed100.json").read_text())
    b = json.loads((tmp_path / "cli" / "random-tiny" / "pairs" / "reach__seed100.json").read_text())
    assert a["bc_loss"] == b["bc_loss"] and a["episodes"] == b["episodes"] and a["row"] == b["row"]
    assert a["params_hash"] == b["params_hash"]  # the device is not part of a result's identity
    res = json.loads((tmp_path / "cli" / "random-tiny" / "result.json").read_text())
    assert res["params"]["device"] == "cpu" and res["encoder_unchanged"] is True
    capsys.readouterr()
    assert main([*argv, "--out", str(tmp_path / "never"), "--device", "gpu"]) == 2
    assert "device='gpu' is not allowed; choose one of ['auto', 'cpu', 'cuda']" in capsys.readouterr().err
    if NO_CUDA:
        with pytest.raises(ValueError, match="device='cuda' was asked for but CUDA is not available"):
            EmbodiedConfig(device="cuda")


def test_flush_denormals_zeroes_denormals_inside_the_block_only():
    import torch

    from spa_lite.utils.device import flush_denormals

    tiny = torch.tensor([1e-40], dtype=torch.float32)  # a float32 denormal
    assert float(tiny * 1.0) > 0
    with flush_denormals() as on:
        if on:  # x86 with SSE3 (every CI machine here)
            assert float(tiny * 1.0) == 0.0
            assert float(torch.sigmoid(torch.tensor([-95.0]))) == 0.0  # NeuS's underflow case
    assert float(tiny * 1.0) > 0  # restored
