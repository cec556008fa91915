"""The positive-control encoders (issue 26): their losses, and that one trained briefly beats random init
on a synthetic, fully informative task (if it does not, the control is broken and this test fails)."""
import math

import pytest
import torch

from spa_lite.configs import make_config
from spa_lite.model.supervised import SupConfig, SupModel, pose_target, si_log_loss
from spa_lite.pretrain import build_model
from spa_lite.probe.dense import run_dense_probe
from spa_lite.probe.synthetic import SyntheticViews


def test_scale_invariant_log_loss_is_zero_exactly_when_it_should_be():
    d = torch.tensor([[[1.0, 2.0], [4.0, 0.0]]])
    exact = torch.log(d.clamp_min(1e-6))
    assert float(si_log_loss(exact, d, 0.5)) == pytest.approx(0.0, abs=1e-12)
    scaled = exact + math.log(3.0)  # the truth times 3
    assert float(si_log_loss(scaled, d, 1.0)) == pytest.approx(0.0, abs=1e-10)
    assert float(si_log_loss(scaled, d, 0.5)) == pytest.approx(0.5 * math.log(3.0) ** 2, rel=1e-6)
    assert float(si_log_loss(torch.zeros(1, 2, 2), d, 0.5)) > 0
    # invalid pixels (depth 0) carry no loss
    assert float(si_log_loss(exact + torch.tensor([[[0.0, 0.0], [0.0, 9.0]]]), d, 0.5)) == pytest.approx(0.0, abs=1e-12)


def test_the_sup_method_is_a_preset_with_its_targets():
    cfg = make_config("sup", "tiny", {"model.target": "xyz"})
    assert cfg.method == "sup" and cfg.model.target == "xyz"
    model = build_model(cfg)
    assert isinstance(model, SupModel) and model.pose_head is not None
    with pytest.raises(ValueError, match="target"):
        SupConfig(target="semantics")
    c2w = torch.eye(4)[None]
    c2w[0, :3, 3] = torch.tensor([1.0, 2.0, 3.0])
    assert pose_target(c2w)[0].tolist() == [1, 0, 0, 0, 1, 0, 0, 0, 1, 1, 2, 3]


def _batch(ds, idx):
    s = [ds[i] for i in idx]
    return {k: torch.stack([x[k] for x in s]) for k in ("rgb", "depth", "K", "cam2world")}


@pytest.mark.parametrize("target", ["depth", "xyz"])
def test_both_targets_train(target):
    ds = SyntheticViews(scenes=4, views=2, size=32, seed=0)
    torch.manual_seed(0)
    cfg = make_config("sup", "tiny", {"model.target": target, "encoder.img_size": 32})
    model = build_model(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    losses = []
    for step in range(30):
        out = model(_batch(ds, [step % 4, (step + 1) % 4]))
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        losses.append(float(out["loss"]))
    assert all(math.isfinite(x) for x in losses)
    assert sum(losses[-5:]) / 5 < 0.8 * sum(losses[:5]) / 5, losses


@pytest.fixture(scope="module")
def mix_data():
    from spa_lite.data import build_dataset

    # generated scenes the shipped encoders never saw (their data is seed 0)
    return build_dataset(mix={"rooms": 0.25, "tabletop": 0.25, "objects": 0.25, "metaworld": 0.25}, scenes=80,
                         views=4, size=64, seed=11, progress=False)


def test_the_shipped_depth_control_beats_random_init_on_the_normal_probe(mix_data, tmp_path):
    """The positive control must be positive: on held-out generated scenes (every image's normals are
    determined by its geometry) zoo:sup-depth-5k beats random init on the DPT normal probe, resolved.
    If a retrained or mis-converted control does not, this test fails. (Measured on 200 scenes: 25.8°
    vs 34.5°; on SyntheticViews' floor-and-sphere, random init + a DPT probe already reads depth from
    the smooth colours, so that toy is no test of the control.)"""
    from spa_lite.stats import paired_difference

    rows = {}
    for spec in ("zoo:sup-depth-5k", "random:tiny"):
        rows[spec] = run_dense_probe(spec, mix_data, tmp_path / spec.replace(":", "_"), task="normals", head="dpt",
                                     progress=False, n_boot=500)
    import pandas as pd

    a = pd.read_csv(tmp_path / "zoo_sup-depth-5k" / "images.csv", dtype={"scene_id": str})
    b = pd.read_csv(tmp_path / "random_tiny" / "images.csv", dtype={"scene_id": str})
    d = paired_difference(a["angle_deg"], b["angle_deg"], groups=a["scene_id"].to_numpy(), n_boot=500)
    assert rows["zoo:sup-depth-5k"]["fit"]["fit"] == "ok"
    assert d.hi < 0, d  # lower angle error, resolved


@pytest.mark.parametrize("target,metrics", [("depth", {"depth_abs_rel", "depth_si_abs_rel", "normal_angle_deg"}),
                                            ("xyz", {"xyz_error_m", "pose_rotation_deg", "pose_centre_m"})])
def test_a_sup_run_has_a_heldout_report_on_its_own_objective(tmp_path, target, metrics):
    from spa_lite.pretrain import run
    from spa_lite.train.heldout import heldout_report

    ds = SyntheticViews(scenes=4, views=2, size=32, seed=0)
    out = run("sup", "tiny", data=ds, out=tmp_path / "run", steps=3, progress=False,
              **{"model.target": target, "encoder.img_size": 32})
    rep = heldout_report(out, SyntheticViews(scenes=3, views=2, size=32, seed=1), progress=False, n_boot=100)
    assert set(rep["variants"]) == {"trained", "untrained"}
    assert set(rep["variants"]["trained"]) == metrics
    assert set(rep["differences"]["trained − untrained"]) == metrics
    if target == "xyz":  # a rotation error is an angle
        assert 0 <= rep["variants"]["untrained"]["pose_rotation_deg"]["estimate"] <= 180


def test_demo_frames_samples_and_standardises(monkeypatch):
    import numpy as np

    import spa_lite.embodied.demos as demos
    from spa_lite.embodied.state_frames import DemoFrames

    def fake(cfg, progress=True):
        rng = np.random.default_rng(cfg.seed)
        return [{"frames": rng.integers(0, 255, (40, 16, 16, 3), dtype=np.uint8),
                 "obs": rng.normal(3.0, 2.0, (40, 39)).astype(np.float32) * np.r_[np.ones(38), 0.0],
                 "episode_seed": 1_000_000 + 10_000 * cfg.seed + k} for k in range(cfg.n_demos)]

    monkeypatch.setattr(demos, "load_demos", fake)
    train = DemoFrames(tasks=["button-press-topdown"], demos=2, seed=7, views=4, size=16)
    assert len(train) == 2 * 10  # starts 0..9 of a 10-frame span, per episode
    s = train[3]
    assert s["rgb"].shape == (4, 3, 16, 16) and s["state"].shape == (4, 39)
    allstate = torch.cat([train[i]["state"] for i in range(len(train))])
    assert abs(float(allstate[:, :38].mean())) < 0.1 and float(allstate[:, 38].abs().max()) == 0.0  # constant dim
    held = DemoFrames(tasks=["button-press-topdown"], demos=1, seed=8, views=4, size=16, stats=train.stats)
    assert np.array_equal(held.stats[0], train.stats[0])
    # the state target trains the [CLS] head
    cfg = make_config("sup", "tiny", {"model.target": "state", "encoder.img_size": 16, "encoder.patch_size": 8})
    model = build_model(cfg)
    batch = {k: torch.stack([train[i][k] for i in range(2)]) for k in ("rgb", "state")}
    out = model(batch)
    assert out["loss"] > 0 and model.head is None and model.state_head.out_features == 39
    out["loss"].backward()
    assert model.encoder.cls_token.grad is not None and float(model.encoder.cls_token.grad.abs().sum()) > 0


def test_decoded_family_reads_the_state_heads_prediction(monkeypatch, tmp_path):
    """``decoded:<sup state run>``: the run's own head on [CLS] as the feature (issue 26's BC diagnostic)."""
    import numpy as np

    import spa_lite.embodied.demos as demos
    from spa_lite.embodied.state_frames import DemoFrames
    from spa_lite.model.registry import load_encoder, method_name
    from spa_lite.pretrain import run
    from spa_lite.train.report import load_run_model
    from spa_lite.train.synthetic import SyntheticRooms

    def fake(cfg, progress=True):
        rng = np.random.default_rng(cfg.seed)
        return [{"frames": rng.integers(0, 255, (40, 16, 16, 3), dtype=np.uint8),
                 "obs": rng.normal(0.0, 1.0, (40, 39)).astype(np.float32),
                 "episode_seed": 1_000_000 + 10_000 * cfg.seed + k} for k in range(cfg.n_demos)]

    monkeypatch.setattr(demos, "load_demos", fake)
    data = DemoFrames(tasks=["button-press-topdown"], demos=2, seed=7, views=2, size=16)
    out = run("sup", "tiny", data=data, out=tmp_path / "sup", steps=2, batch_size=2, progress=False,
              **{"model.target": "state", "encoder.img_size": 16, "encoder.patch_size": 8})
    dec = load_encoder(f"decoded:{out}")
    model, _ = load_run_model(out)
    x = torch.rand(3, 3, 16, 16, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        want = model.state_head(model.encoder.forward_features(x)["cls"])
    got = dec.forward_features(x)
    assert got["cls"].shape == (3, 39) and torch.allclose(got["cls"], want, atol=1e-6)
    assert dec.embed_dim == 39 and dec.config.img_size == 16 and method_name(f"decoded:{out}") == "decoded-sup"
    mae = run("mae", "tiny", data=SyntheticRooms(scenes=2, views=2, size=32), out=tmp_path / "mae", steps=1,
              batch_size=1, img_size=32, progress=False)
    with pytest.raises(ValueError, match="is a 'mae' run with target None; allowed: a sup run with target 'state'"):
        load_encoder(f"decoded:{mae}")
    with pytest.raises(ValueError, match="is not a run folder"):
        load_encoder(f"decoded:{tmp_path / 'nothing'}")


def test_dmc_state_frames(tmp_path):
    """The DMC state control's data: frames of the SAC expert's demos with the flat state behind each, standardised;
    tasks of two state widths are refused (one control per task)."""
    import numpy as np

    from spa_lite.embodied.state_frames import DemoFrames

    ds = DemoFrames(suite="dmc", tasks=["reacher-easy"], demos=1, size=16, seed=7, root=tmp_path, progress=False)
    s = ds[0]
    assert s["rgb"].shape == (4, 3, 16, 16) and s["state"].shape == (4, 6) and ds.tasks == ["reacher-easy"]
    obs = np.concatenate([e["obs"] for e in ds.episodes])
    z = (obs - ds.stats[0]) / ds.stats[1]
    assert np.allclose(z.mean(0), 0, atol=1e-4)
    with pytest.raises(ValueError, match="widths"):
        DemoFrames(suite="dmc", tasks=["reacher-easy", "walker-stand"], demos=1, size=16, seed=7, root=tmp_path,
                   progress=False)
    with pytest.raises(ValueError, match="suite='gym'"):
        DemoFrames(suite="gym")


def test_adroit_state_frames_are_the_demo_experts_frames_and_observations(tmp_path):
    """The relocate state control's data: vil_camera frames of relocate's demos (family 7, not the BC demos' 0) with
    the 39-D observation behind each frame; the frames are the demos' own, picked per sample."""
    import numpy as np

    from spa_lite.embodied import adroit
    from spa_lite.embodied.state_frames import DemoFrames

    ds = DemoFrames(suite="adroit", tasks=["relocate"], demos=1, size=16, seed=7, root=tmp_path, progress=False)
    s = ds[0]
    assert s["rgb"].shape == (4, 3, 16, 16) and s["state"].shape == (4, 39) and ds.tasks == ["relocate"]
    demo = adroit.collect_demos("relocate", n=1, size=16, seed=7, root=tmp_path, progress=False)[0]
    assert ds.episodes[0]["episode_seed"] == demo["episode_seed"] >= adroit.DEMO_SEED_BASE + 70_000
    _, frames = ds.samples[0]
    np.testing.assert_array_equal((s["rgb"].numpy() * 255).round().astype(np.uint8).transpose(0, 2, 3, 1),
                                  demo["frames"][frames])
    np.testing.assert_allclose(s["state"].numpy() * ds.stats[1] + ds.stats[0], demo["state"][frames], atol=1e-5)
