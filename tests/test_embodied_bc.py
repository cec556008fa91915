"""Behaviour cloning, the VC-1 policy input, rollouts and the runner (resume, frozen encoder)."""
import json
import os

import numpy as np
import pandas as pd
import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")

from spa_lite import load_encoder  # noqa: E402
from spa_lite.embodied.bc import (BCConfig, FeatureConfig, bc_dataset, embed_frames, encoder_fingerprint,  # noqa: E402
                                  train_bc)
from spa_lite.embodied.demos import DemoConfig, load_demos  # noqa: E402
from spa_lite.embodied.envs import PixelRenderer, make_env  # noqa: E402
from spa_lite.embodied.policy import BCPolicy, HistoryBuffer, PolicyConfig, fuse_history  # noqa: E402
from spa_lite.embodied.results import COLUMNS, success_table  # noqa: E402
from spa_lite.embodied.rollout import Agent, policy_spec, rollout_episode, run_episodes  # noqa: E402
from spa_lite.embodied.runner import EmbodiedConfig, method_name, parse_seeds, run_embodied  # noqa: E402
from spa_lite.embodied.stats import EPISODE_COLUMNS  # noqa: E402


def test_flare_history_fusion_matches_vc1_formula_and_the_online_buffer():
    e = torch.arange(12.0).reshape(4, 3) ** 2  # [T=4, D=3]
    f = fuse_history(e, 3)  # [4, 9]
    t = 2
    np.testing.assert_allclose(f[t], torch.cat([e[t - 1] - e[t - 2], e[t] - e[t - 1], e[t]]))
    np.testing.assert_allclose(f[0], torch.cat([torch.zeros(3), torch.zeros(3), e[0]]))  # first frame repeated
    np.testing.assert_allclose(f[1], torch.cat([torch.zeros(3), e[1] - e[0], e[1]]))
    buf = HistoryBuffer(3)
    online = torch.stack([buf.push(x) for x in e])
    np.testing.assert_array_equal(online, f)
    np.testing.assert_array_equal(fuse_history(e, 1), e)


def test_policy_is_bn_mlp_with_small_last_layer():
    p = BCPolicy(PolicyConfig(in_dim=10))
    lin = [m for m in p.modules() if isinstance(m, torch.nn.Linear)]
    assert isinstance(p.norm, torch.nn.BatchNorm1d) and [m.out_features for m in lin] == [256, 256, 256, 4]
    assert lin[-1].weight.abs().max() < 0.01 * lin[0].weight.abs().max() * 2
    with pytest.raises(ValueError, match="history=0"):
        FeatureConfig(history=0)


def test_trifinger_policy_shape_and_fused_adam_is_the_same_update():
    from spa_lite.embodied.bc import train_bc

    x, y = torch.randn(64, 12), torch.randn(64, 3)
    cfg = dict(epochs=3, batch_size=32, lr=1e-4, hidden=64, layers=2, batchnorm=False, last_layer_scale=1.0)
    plain, _ = train_bc(x, y, BCConfig(**cfg), seed=0, progress=False)
    fused, _ = train_bc(x, y, BCConfig(**cfg, fused_adam=True), seed=0, progress=False)
    lin = [m for m in plain.modules() if isinstance(m, torch.nn.Linear)]
    assert isinstance(plain.norm, torch.nn.Identity) and [m.out_features for m in lin] == [64, 64, 3]
    moved = max((a - b).abs().max().item() for a, b in zip(plain.state_dict().values(), fused.state_dict().values()))
    assert moved < 1e-6  # the same Adam, another kernel
    assert lin[-1].weight.abs().max() > 0.02  # PyTorch's init, not VC-1's 1e-2 scale


@pytest.fixture(scope="module")
def state_demos(tmp_path_factory):
    cfg = DemoConfig(task="button-press-topdown", n_demos=8, horizon=150, pixels=False)
    return load_demos(cfg, root=tmp_path_factory.mktemp("demos"), progress=False)


class RandomAgent:
    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)

    def reset(self):
        pass

    def act(self, frame, obs):
        return self.rng.uniform(-1, 1, 4)


def test_bc_on_privileged_state_beats_a_random_policy(state_demos):
    """The BC pipeline is sound: cloning the expert from the 39-D state solves
    button-press-topdown far more often than uniform random actions."""
    fc = FeatureConfig(obs_mode="state")
    x, y = bc_dataset(fc, state_demos, None)
    assert x.shape == (8 * 150, 39) and y.shape == (8 * 150, 4)
    policy, losses = train_bc(x, y, BCConfig(epochs=60), seed=100, progress=False)
    assert losses[-1] < 0.2 * losses[0]
    spec = policy_spec(policy, task="button-press-topdown", features=fc, horizon=150)
    res = run_episodes(spec, list(range(100, 108)), progress=False)
    bc_rate = np.mean([r["success_final"] for r in res])
    env = make_env("button-press-topdown")
    rnd = [rollout_episode(RandomAgent(s), env, None, s, 150)["success_final"] for s in range(100, 108)]
    env.close()
    assert bc_rate >= 0.75 and np.mean(rnd) <= 0.125, (bc_rate, rnd)


def test_same_seed_same_pixel_rollout_and_frozen_encoder():
    enc = load_encoder("random:tiny")
    before = {k: v.clone() for k, v in enc.state_dict().items()}
    fc = FeatureConfig(history=3)
    policy = BCPolicy(PolicyConfig(in_dim=3 * enc.embed_dim + 4)).eval()
    env = make_env("drawer-open")
    ren = PixelRenderer(env, 64, "top_cap2")
    runs = [rollout_episode(Agent(policy, fc, enc), env, ren, s, 12, record=True) for s in (100, 100, 101)]
    frames = np.stack([ren.render(env.data) for _ in range(2)])
    feats = embed_frames(enc, frames)
    ren.close()
    env.close()
    np.testing.assert_array_equal(runs[0]["obs"], runs[1]["obs"])  # bit-identical
    np.testing.assert_array_equal(runs[0]["actions"], runs[1]["actions"])
    assert not np.array_equal(runs[0]["obs"][0], runs[2]["obs"][0])
    assert feats.shape == (2, enc.embed_dim)
    assert all(not p.requires_grad for p in enc.parameters()) and not enc.training
    for k, v in enc.state_dict().items():
        assert torch.equal(v, before[k]), k
    with pytest.raises(ValueError, match="size=60"):
        embed_frames(enc, np.zeros((1, 60, 60, 3), np.uint8))


def test_runner_resumes_and_refuses_mixed_parameters(tmp_path):
    kw = dict(obs_mode="state", tasks="button-press-topdown", demos=2, episodes=2, seeds="100,200", epochs=3,
              horizon=120, workers=1)
    df = run_embodied(EmbodiedConfig(**kw), tmp_path / "out", demo_root=tmp_path / "demos", progress=False)
    assert list(df.columns) == COLUMNS and len(df) == 2
    assert set(df["seed"]) == {100, 200} and df["value"].between(0, 100).all()
    assert (df["benchmark"] == "metaworld").all() and (df["task"] == "button-press-topdown").all()
    pair = tmp_path / "out" / "pairs" / "button-press-topdown__seed100.json"
    mtime = pair.stat().st_mtime_ns
    df2 = run_embodied(EmbodiedConfig(**kw), tmp_path / "out", demo_root=tmp_path / "demos", progress=False)
    assert pair.stat().st_mtime_ns == mtime and df2.equals(df)
    with pytest.raises(ValueError, match="different parameters"):
        run_embodied(EmbodiedConfig(**{**kw, "epochs": 4}), tmp_path / "out", demo_root=tmp_path / "demos",
                     progress=False)
    tab = success_table(df)
    assert "mean" in tab.columns and set(tab["score"]) == {"last epoch"}  # every table names its scoring rule
    eps = pd.read_csv(tmp_path / "out" / "episodes.csv")
    assert list(eps.columns) == EPISODE_COLUMNS and len(eps) == 4  # 2 seeds x 2 episodes, one row each
    assert sorted(eps["episode_seed"]) == [100, 101, 200, 201]
    assert (eps["episode_seed"] == eps["seed"] + eps["episode"]).all()
    for seed, grp in df.groupby("seed"):  # the per-seed rate is the mean of its episodes
        assert grp["value"].iloc[0] == 100.0 * eps.loc[eps["seed"] == seed, "success"].mean()
    res = json.loads((tmp_path / "out" / "result.json").read_text())
    assert res["score_rule"] == "last epoch" and res["obs_mode"] == "state"
    iv = res["interval"]["mean"]
    assert iv["lo"] <= iv["estimate"] <= iv["hi"] and iv["n_units"] == 4


def test_the_numbers_do_not_depend_on_the_number_of_workers(tmp_path):
    """BC trains each seed on one thread (in a worker or in-process) and rollouts are per-episode
    pure functions, so one worker and two give identical policies, curves and episodes."""
    kw = dict(obs_mode="state", tasks="reach", demos=2, episodes=2, seeds="100,200", epochs=4, eval_every=2,
              score="max", horizon=60)
    runs = {w: run_embodied(EmbodiedConfig(**kw, workers=w), tmp_path / f"w{w}", demo_root=tmp_path / "d",
                            progress=False) for w in (1, 2)}
    assert runs[1].equals(runs[2])
    for name in ("reach__seed100.json", "reach__seed200.json"):
        a, b = (json.loads((tmp_path / f"w{w}" / "pairs" / name).read_text()) for w in (1, 2))
        assert a["bc_loss"] == b["bc_loss"] and a["curve"] == b["curve"] and a["episodes"] == b["episodes"]
        assert [c["epoch"] for c in a["curve"]] == [2, 4]  # snapshots every 2 epochs, then the last
        assert a["scored_epoch"] in (2, 4)
    res = json.loads((tmp_path / "w1" / "result.json").read_text())
    assert res["score_rule"] == "max over evals every 2 epochs (VC-1)"


def test_runner_with_pixels_keeps_the_encoder_frozen(tmp_path):
    kw = dict(tasks="button-press-topdown", demos=1, episodes=1, seeds=[100], epochs=2, horizon=100, workers=1)
    run_embodied(EmbodiedConfig(**kw), tmp_path / "o", demo_root=tmp_path / "d", progress=False)
    res = json.loads((tmp_path / "o" / "result.json").read_text())
    assert res["encoder_unchanged"] is True
    assert res["encoder_fingerprint"] == encoder_fingerprint(load_encoder("random:tiny"))
    assert res["params"]["size"] == 64 and "environment" in res
    assert list((tmp_path / "d").glob("*/features_*.pt"))  # features cached beside the demos


def test_bad_input_names_the_parameter():
    with pytest.raises(ValueError, match="seeds='100,x'"):
        parse_seeds("100,x")
    with pytest.raises(ValueError, match="seeds="):
        parse_seeds([100, 100])
    with pytest.raises(ValueError, match="demos=0"):
        EmbodiedConfig(demos=0)
    with pytest.raises(ValueError, match="task='hamer'"):
        EmbodiedConfig(tasks="hamer")
    with pytest.raises(ValueError, match="score='max' needs eval_every"):
        EmbodiedConfig(score="max")
    with pytest.raises(ValueError, match="obs_mode='rgb'"):
        EmbodiedConfig(obs_mode="rgb")
    with pytest.raises(ValueError, match=r"seeds=\[100, 110\] with episodes=25"):
        EmbodiedConfig(seeds=[100, 110])  # episode seeds 100..124 and 110..134 would overlap
    with pytest.raises(ValueError, match="budget='huge'"):
        EmbodiedConfig.from_budget("huge")
    assert EmbodiedConfig.from_budget("paper").seeds == [100, 200, 300, 400, 500]
    assert EmbodiedConfig.from_budget("default", episodes=7).budget == "default+episodes"
    with pytest.raises(ValueError, match="demonstration"):
        bc_dataset(FeatureConfig(obs_mode="state"), [], None)
    with pytest.raises(ValueError, match="encoder path"):
        run_embodied(EmbodiedConfig(encoder="/nonexistent/run", tasks="reach", demos=1), "/tmp/never", progress=False)
    assert method_name("random:tiny") == "random-tiny" and method_name("runs/spa_tiny") == "spa_tiny"
    assert method_name("control:pixels8") == "control-pixels8"
    with pytest.raises(ValueError, match="control:noise"):
        run_embodied(EmbodiedConfig(encoder="control:noise", tasks="reach", demos=1), "/tmp/never", progress=False)


def test_cli_rejects_bad_input_with_a_message(tmp_path, capsys):
    from spa_lite.embodied.__main__ import main

    assert main(["--seeds", "100,x", "--out", str(tmp_path)]) == 2
    assert "seeds='100,x'" in capsys.readouterr().err
    assert main(["--tasks", "nope", "--out", str(tmp_path)]) == 2
    assert "task='nope'" in capsys.readouterr().err
    assert main(["--demos", "0", "--out", str(tmp_path)]) == 2
    assert "demos=0" in capsys.readouterr().err
    assert main(["--budget", "huge", "--out", str(tmp_path)]) == 2
    assert "budget='huge'" in capsys.readouterr().err
    assert main(["--encoder", "control:noise", "--out", str(tmp_path), "--budget", "smoke"]) == 2
    assert "control:noise" in capsys.readouterr().err
