"""The loop: resume equals an uninterrupted run (exactly, on CPU), NaN guard, learning, run folder."""
import pandas as pd
import pytest
import torch

import spa_lite
from spa_lite.model.encoder import build_encoder
from spa_lite.model.mae import MAEConfig, MAEModel
from spa_lite.pretrain import run
from spa_lite.train.checkpoint import load_checkpoint
from spa_lite.train.config import TrainConfig
from spa_lite.train.loop import NonFiniteLossError, train
from spa_lite.train.synthetic import SyntheticRooms

DATA = SyntheticRooms(scenes=3, views=2, size=32, seed=0)
# drop_path uses the global torch RNG, color jitter its own generator, masking the model generator:
# a bit-identical resume must restore all three.
KW = dict(img_size=32, drop_path=0.1, mask_ratio=0.75, batch_size=2, ckpt_every=2, lr=2e-3, steps=6,
          augment="color_jitter", jitter_prob=0.5, progress=False)


def _numbers(out):
    df = pd.read_csv(out / "metrics.csv")
    return df.drop(columns=["time_s", "elapsed_s", "cpu_s"])


class Faulty(MAEModel):
    """MAE whose ``fail_at``-th forward raises (a crash) or returns a NaN loss."""

    def __init__(self, *a, fail_at=None, mode="nan", **k):
        super().__init__(*a, **k)
        self.calls, self.fail_at, self.mode = 0, fail_at, mode

    def forward(self, batch, generator=None):
        self.calls += 1
        out = super().forward(batch, generator)
        if self.calls == self.fail_at:
            if self.mode == "crash":
                raise KeyboardInterrupt("simulated kill")
            out["loss"] = out["loss"] * float("nan")
        return out


def _loop(out, fail_at=None, mode="nan", stop_after=None):
    cfg = TrainConfig(steps=6, batch_size=2, ckpt_every=2, lr=2e-3, augment="color_jitter")
    torch.manual_seed(0)
    m = Faulty(build_encoder("tiny", seed=0, img_size=32, drop_path=0.1), MAEConfig(mask_ratio=0.75),
               fail_at=fail_at, mode=mode)
    return train(m, DATA, cfg, out, run_config={"test": 1}, method="mae", stop_after=stop_after, progress=False)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("full") / "run"
    run("mae", "tiny", data=DATA, out=out, **KW)
    return out


def test_stop_and_resume_equals_uninterrupted(uninterrupted, tmp_path):
    out = tmp_path / "run"
    run("mae", "tiny", data=DATA, out=out, stop_after=3, **KW)
    assert load_checkpoint(out / "checkpoint.pt")["step"] == 3
    assert len(pd.read_csv(out / "metrics.csv")) == 3
    run("mae", "tiny", data=DATA, out=out, **KW)  # the same call resumes
    pd.testing.assert_frame_equal(_numbers(out), _numbers(uninterrupted), check_exact=True)
    a, b = load_checkpoint(out / "checkpoint.pt"), load_checkpoint(uninterrupted / "checkpoint.pt")
    assert a["step"] == b["step"] == 6
    for key in ("model", "encoder_ema"):
        for name, t in a[key].items():
            assert torch.equal(t, b[key][name]), (key, name)
    assert run("mae", "tiny", data=DATA, out=out, **KW) == out  # finished: a rerun is a no-op
    assert load_checkpoint(out / "checkpoint.pt")["step"] == 6


def test_killed_run_resumes_from_last_checkpoint(tmp_path):
    ref = tmp_path / "ref"
    _loop(ref)
    out = tmp_path / "killed"
    with pytest.raises(KeyboardInterrupt):
        _loop(out, fail_at=5, mode="crash")  # dies inside step 5; checkpoint of step 4 is on disk
    assert load_checkpoint(out / "checkpoint.pt")["step"] == 4
    _loop(out)
    pd.testing.assert_frame_equal(_numbers(out), _numbers(ref), check_exact=True)


def test_nan_guard_stops_and_keeps_last_good_checkpoint(tmp_path):
    out = tmp_path / "nan"
    with pytest.raises(NonFiniteLossError, match=r"step 5 .*loss=nan.*step 4"):
        _loop(out, fail_at=5)
    ck = load_checkpoint(out / "checkpoint.pt")
    assert ck["step"] == 4
    assert all(torch.isfinite(t).all() for t in ck["model"].values() if t.is_floating_point())
    assert pd.read_csv(out / "metrics.csv")["step"].max() == 4


def test_resume_with_other_config_raises(uninterrupted):
    with pytest.raises(ValueError, match="different config.*lr"):
        run("mae", "tiny", data=DATA, out=uninterrupted, **{**KW, "lr": 1e-3})


def test_restart_if_changed_moves_the_old_run_aside(tmp_path):
    out = tmp_path / "run"
    kw = dict(img_size=32, steps=2, batch_size=1, progress=False)
    run("mae", "tiny", data=DATA, out=out, **kw)
    run("mae", "tiny", data=DATA, out=out, if_changed="restart", **kw)  # same config: resumes, nothing moved
    assert not (tmp_path / "run.stale-0").exists()
    run("mae", "tiny", data=DATA, out=out, if_changed="restart", lr=5e-4, **kw)
    assert (tmp_path / "run.stale-0" / "checkpoint.pt").is_file()
    assert load_checkpoint(out / "checkpoint.pt")["config"]["train"]["lr"] == 5e-4
    with pytest.raises(ValueError, match="if_changed"):
        run("mae", "tiny", data=DATA, out=out, if_changed="ignore", **kw)


def test_run_folder_and_load_encoder_returns_frozen_ema(uninterrupted):
    for name in ("checkpoint.pt", "metrics.csv", "config.json", "environment.json"):
        assert (uninterrupted / name).is_file()
    cfg = spa_lite.utils.io.read_json(uninterrupted / "config.json")
    assert cfg["method"] == "mae" and cfg["model"]["mask_ratio"] == 0.75 and cfg["train"]["steps"] == 6
    assert "packages" in spa_lite.utils.io.read_json(uninterrupted / "environment.json")
    df = pd.read_csv(uninterrupted / "metrics.csv")
    assert list(df["step"]) == [1, 2, 3, 4, 5, 6]
    for col in ("loss", "loss/mae", "metric/psnr", "lr", "grad_norm", "clipped", "time_s"):
        assert col in df.columns
    assert df["clipped"].isin([0.0, 1.0]).all()
    assert ((df["grad_norm"] > cfg["train"]["grad_clip"]) == (df["clipped"] == 1.0)).all()
    ck = torch.load(uninterrupted / "checkpoint.pt", weights_only=False)
    for key in ("encoder_config", "encoder_ema", "encoder", "model", "optimizer", "scheduler", "step", "config", "rng"):
        assert key in ck
    enc = spa_lite.load_encoder(uninterrupted)
    assert not enc.training and not any(p.requires_grad for p in enc.parameters())
    sd = enc.state_dict()
    assert all(torch.equal(sd[k], ck["encoder_ema"][k]) for k in ck["encoder_ema"])
    assert any(not torch.equal(ck["encoder_ema"][k], ck["encoder"][k]) for k in ck["encoder"])  # EMA ≠ raw


def test_short_run_on_fixed_batch_lowers_the_loss(tmp_path):
    one = SyntheticRooms(scenes=1, views=2, size=32, seed=1)
    out = run("mae", "tiny", data=one, out=tmp_path / "fit", steps=40, batch_size=1, lr=2e-3, img_size=32,
              mask_ratio=0.5, augment="none", progress=False, ckpt_every=40)
    df = pd.read_csv(out / "metrics.csv")
    for col in [c for c in df.columns if c.startswith("loss")]:
        assert df[col].iloc[-5:].mean() < 0.7 * df[col].iloc[:5].mean(), col
    assert df["metric/psnr"].iloc[-5:].mean() > df["metric/psnr"].iloc[:5].mean() + 1.0


def test_random_method_writes_an_untrained_encoder(tmp_path):
    out = run("random", "tiny", out=tmp_path / "rand", seed=3)
    enc = spa_lite.load_encoder(out)
    ref = build_encoder("tiny", seed=3)
    assert all(torch.equal(v, ref.state_dict()[k]) for k, v in enc.state_dict().items())
    assert spa_lite.utils.io.read_json(out / "config.json")["method"] == "random"
    other = spa_lite.load_encoder(run("random", "tiny", out=tmp_path / "rand4", seed=4))
    assert not torch.equal(other.cls_token, enc.cls_token)


def test_grad_accum_matches_the_larger_batch(tmp_path):
    kw = dict(img_size=32, mask_ratio=0.5, lr=1e-3, steps=3, augment="none", progress=False, ckpt_every=3)
    a = run("mae", "tiny", data=DATA, out=tmp_path / "a", batch_size=2, grad_accum=1, **kw)
    b = run("mae", "tiny", data=DATA, out=tmp_path / "b", batch_size=1, grad_accum=2, **kw)
    da, db = pd.read_csv(a / "metrics.csv"), pd.read_csv(b / "metrics.csv")
    for col in ("loss", "grad_norm"):
        assert da[col].tolist() == pytest.approx(db[col].tolist(), rel=1e-4), col


def test_bf16_autocast_runs(tmp_path):
    out = run("mae", "tiny", data=DATA, out=tmp_path / "bf16", steps=2, batch_size=1, img_size=32, bf16=True,
              progress=False)
    df = pd.read_csv(out / "metrics.csv")
    assert len(df) == 2 and df["loss"].notna().all()


def test_heldout_scores_and_baseline():
    from spa_lite.train.report import evaluate_heldout

    class Oracle(torch.nn.Module):
        """Renders either the ground truth or each view's mean (the baseline itself)."""

        def __init__(self, mean):
            super().__init__()
            self.mean = mean

        def render_images(self, batch, chunk=None):
            rgb, depth = batch["rgb"], batch["depth"]
            if not self.mean:
                return {"rgb": rgb, "depth": depth}
            valid = depth > 0
            n = valid.flatten(2).sum(-1)
            m_rgb = (rgb * valid[:, :, None]).flatten(3).sum(-1) / n[..., None]
            m_d = (depth * valid).flatten(2).sum(-1) / n
            return {"rgb": m_rgb[..., None, None].expand_as(rgb), "depth": m_d[..., None, None].expand_as(depth)}

    perfect = evaluate_heldout(Oracle(False), DATA)
    assert perfect["depth_abs_rel"] == 0 and perfect["psnr"] == pytest.approx(100.0)
    assert perfect["views"] == 6 and 5 < perfect["baseline_psnr"] < 40 and perfect["baseline_depth_abs_rel"] > 0.05
    same = evaluate_heldout(Oracle(True), DATA)
    assert same["psnr"] == pytest.approx(same["baseline_psnr"], rel=1e-5)
    assert same["depth_abs_rel"] == pytest.approx(same["baseline_depth_abs_rel"], rel=1e-5)


def test_snapshots_keep_the_ema_encoder_of_their_step_and_survive_a_resume(uninterrupted, tmp_path):
    """A run with snapshot_steps=(3,), interrupted at step 4 and resumed, keeps snapshots/step_000003
    whose EMA encoder is the one an uninterrupted run has at step 3; the run itself ends equal to a
    run without snapshots (snapshot_steps is operational), and the snapshot never resumes."""
    from spa_lite.train.loop import snapshot_dir

    out = tmp_path / "run"
    run("mae", "tiny", data=DATA, out=out, stop_after=4, snapshot_steps=[3], **KW)
    snap = snapshot_dir(out, 3)
    at3 = spa_lite.load_encoder(snap).state_dict()
    ref = tmp_path / "ref"
    run("mae", "tiny", data=DATA, out=ref, stop_after=3, **KW)  # stops at 3 with its checkpoint
    ref3 = spa_lite.load_encoder(ref).state_dict()
    assert all(torch.equal(at3[k], ref3[k]) for k in ref3)
    run("mae", "tiny", data=DATA, out=out, snapshot_steps=[3], **KW)
    pd.testing.assert_frame_equal(_numbers(out), _numbers(uninterrupted))
    snap_ck = torch.load(snap / "checkpoint.pt", weights_only=False)
    assert snap_ck["step"] == 3 and "optimizer" not in snap_ck
    assert pd.read_csv(snap / "metrics.csv")["step"].max() == 3
    with pytest.raises(ValueError, match="snapshot_steps"):
        TrainConfig(snapshot_steps=[0])
