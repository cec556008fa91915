"""TriFinger (CortexBench's reach-cube / move-cube rebuilt on trifinger-simulation 2.0.0): protocol numbers, the
controller, the score rules, the camera, the experts and the evaluation's long format, goal conditioning and resume."""
import json

import numpy as np
import pytest

pytest.importorskip("trifinger_simulation")

from spa_lite.embodied.trifinger import (CAMERA60, CUBE_HALF, GOAL_DIST, PROPRIO_DIM, START_RADIUS,  # noqa: E402
                                         TRIFINGER_TASKS, TriFingerEnv, collect_demos, expert_id, goal_frame,
                                         resolve_trifinger_task, run_expert_episode, sample_start)
from spa_lite.embodied.vc1 import SUITES  # noqa: E402


@pytest.fixture(scope="module")
def reach():
    with TriFingerEnv("reach-cube") as env:
        yield env


@pytest.fixture(scope="module")
def move():
    with TriFingerEnv("move-cube") as env:
        yield env


def test_tasks_match_the_protocol_and_the_vc1_suite():
    assert tuple(TRIFINGER_TASKS) == SUITES["trifinger"].tasks
    r, m = TRIFINGER_TASKS["reach-cube"], TRIFINGER_TASKS["move-cube"]
    assert (r.horizon, r.act_dim, r.max_a, r.fix_cube, r.goal_conditioned) == (5, 3, 0.05, True, False)
    assert (m.horizon, m.act_dim, m.max_a, m.fix_cube, m.goal_conditioned) == (10, 9, 0.08, False, True)
    assert (r.bc_epochs, r.eval_every, m.bc_epochs, m.eval_every) == (100, 5, 1000, 25)
    for t in TRIFINGER_TASKS.values():
        assert resolve_trifinger_task(t.cortexbench) is t
    with pytest.raises(ValueError, match=r"task='push'.*reach-cube.*move-cube"):
        resolve_trifinger_task("push")


def test_starts_follow_the_stated_distribution():
    for seed in range(200):
        s = sample_start("move-cube", seed)
        assert np.hypot(*s["cube"][:2]) <= START_RADIUS + 1e-12 and s["cube"][2] == CUBE_HALF
        d = np.linalg.norm(s["goal"] - s["cube"])
        assert GOAL_DIST[0] <= d <= GOAL_DIST[1] and np.hypot(*s["goal"][:2]) <= START_RADIUS + 1e-12
        r = sample_start("reach-cube", seed)
        np.testing.assert_array_equal(r["goal"], r["cube"])
    np.testing.assert_array_equal(sample_start("move-cube", 3)["cube"], sample_start("move-cube", 3)["cube"])
    assert not np.allclose(sample_start("move-cube", 3)["cube"], sample_start("move-cube", 4)["cube"])


def test_actions_move_the_plan_by_max_a_and_the_controller_tracks_it(reach, move):
    s0 = reach.reset(5)
    assert s0.shape == (TRIFINGER_TASKS["reach-cube"].state_dim,) == (12,)
    plan0, ft0 = reach.plan.copy(), reach.fingertips()
    reach.step(np.array([0.0, 0.0, 0.4]))  # up 2 cm, in free space
    np.testing.assert_allclose(reach.plan - plan0, [0, 0, 0.02, 0, 0, 0, 0, 0, 0], atol=1e-12)
    ft1 = reach.fingertips()
    assert np.linalg.norm(ft1[:3] - reach.plan[:3]) < 0.004  # the impedance controller follows the plan
    assert np.abs(ft1[3:] - ft0[3:]).max() < 0.003  # reach moves finger 0 only; the others hold
    reach.step(np.array([5.0, -5.0, 0.0]))  # clipped to [-1, 1] x 5 cm
    np.testing.assert_allclose(reach.plan[:3] - plan0[:3], [0.05, -0.05, 0.02], atol=1e-12)
    with pytest.raises(ValueError, match=r"shape \(9,\).*\(3,\)"):
        reach.step(np.zeros(9))
    s = move.reset(5)
    assert s.shape == (19,)
    np.testing.assert_allclose(s[:PROPRIO_DIM], 100 * move.fingertips(), rtol=1e-5)
    np.testing.assert_allclose(s[-3:], 100 * move.goal, rtol=1e-5)


def test_scaled_success_rules(reach, move):
    reach.reset(11)
    assert reach.scaled_success() == pytest.approx(0.0, abs=1e-12)  # nothing has moved yet
    c, _ = reach.cube_pose()
    for _ in range(5):
        _, r, done, info = reach.step(np.clip((c - reach.plan[:3]) / 0.05, -1, 1))
    ft = reach.fingertips()[:3]
    d0 = np.linalg.norm(reach.ft_init[:3] - c) - CUBE_HALF
    by_hand = 1 - min(1, max(np.linalg.norm(ft - c) - CUBE_HALF, 0) / d0)
    assert done and reach.scaled_success() == pytest.approx(by_hand) and by_hand > 0.8
    np.testing.assert_allclose(reach.cube_pose()[0], c, atol=1e-9)  # reach's cube is fixed: pushing it moves nothing
    move.reset(11)
    assert move.scaled_success() == pytest.approx(0.0, abs=1e-12)
    import pybullet

    half = move.cube_init + 0.5 * (move.goal - move.cube_init)
    pybullet.resetBasePositionAndOrientation(move.cube._object_id, half.tolist(), [0, 0, 0, 1],
                                             physicsClientId=move._cid)
    assert move.scaled_success() == pytest.approx(0.5)
    pybullet.resetBasePositionAndOrientation(move.cube._object_id, move.goal.tolist(), [0, 0, 0, 1],
                                             physicsClientId=move._cid)
    assert move.scaled_success() == pytest.approx(1.0)


def test_camera60_renders_the_scene_deterministically(reach):
    assert CAMERA60["fov"] == 52 and CAMERA60["position"] == (0.2496, 0.2458, 0.4190)
    reach.reset(2)
    a = reach.render(32)
    assert a.shape == (32, 32, 3) and a.dtype == np.uint8 and a.std() > 10
    np.testing.assert_array_equal(a, reach.render(32))
    reach.reset(3)  # another cube position: another image
    assert np.abs(reach.render(32).astype(int) - a).mean() > 0.5


def test_experts_are_deterministic_and_do_the_task(reach, move):
    r = [run_expert_episode(reach, 1_000_000 + k, None)["scaled_success"] for k in range(4)]
    m = [run_expert_episode(move, 1_000_000 + k, None) for k in range(3)]
    assert min(r) > 0.75 and min(e["scaled_success"] for e in m) > 0.6  # measured: reach 0.90, move 0.89 on average
    again = run_expert_episode(move, 1_000_000, 16)
    np.testing.assert_array_equal(again["actions"], m[0]["actions"])
    assert again["frames"].shape == (11, 16, 16, 3) and again["state"].shape == (11, 19)
    assert again["actions"].shape == (10, 9) and np.abs(again["actions"]).max() <= 1
    # move's goal frame is the expert's last frame; the env is back at the episode's start
    g = goal_frame(move, 1_000_000, 16)
    np.testing.assert_array_equal(g, again["frames"][-1])
    np.testing.assert_allclose(move.state(), again["state"][0], atol=1e-5)
    assert len(expert_id("reach-cube")) == 12 and expert_id("reach-cube") != expert_id("move-cube")


def test_privileged_state_bc_clearly_beats_a_random_policy(reach):
    """BC on the privileged state (fingertips + cube) from 10 reach-cube expert demos, with the suite's TriFinger BC
    (2000x2000 MLP, lr 1e-4, batch 32, 100 epochs), against uniform random actions on 4 unseen starts: BC's mean
    scaled success is at least 0.6 and 0.4 above random's (measured: BC 0.83-0.92, random 0-0.15, zero action 0)."""
    import torch

    from spa_lite.embodied.bc import BCConfig, train_bc
    from spa_lite.embodied.cortexbench_eval import get_suite, suite_dataset

    demos = [run_expert_episode(reach, 1_000_000 + k, None) for k in range(10)]
    x, y = suite_dataset(demos, None, history=1, obs_mode="state")
    policy, _ = train_bc(x, y, BCConfig(epochs=100, batch_size=32, lr=1e-4, **get_suite("trifinger").bc), seed=0,
                         progress=False)
    rng = np.random.default_rng(0)

    def episode(act, seed):
        s, done = reach.reset(seed), False
        while not done:
            s, _, done, _ = reach.step(act(s))
        return reach.scaled_success()

    with torch.no_grad():
        bc = np.mean([episode(lambda s: policy(torch.as_tensor(s)[None])[0].numpy(), 100 + k) for k in range(4)])
    rnd = np.mean([episode(lambda s: rng.uniform(-1, 1, y.shape[1]), 100 + k) for k in range(4)])
    assert bc >= 0.6 and bc >= rnd + 0.4, (bc, rnd)


def test_dataset_uses_the_first_t_rows_and_the_last_frame_as_goal():
    import torch

    from spa_lite.embodied.cortexbench_eval import suite_dataset

    demo = {"actions": np.zeros((3, 9), np.float32), "state": np.arange(4 * 19, dtype=np.float32).reshape(4, 19)}
    emb = torch.arange(4 * 2, dtype=torch.float32).reshape(4, 2)
    x, y = suite_dataset([demo], [emb], history=1, proprio_dim=9, goal=True)
    assert x.shape == (3, 2 + 9 + 2) and y.shape == (3, 9)
    np.testing.assert_array_equal(x[:, :2], emb[:3])
    np.testing.assert_array_equal(x[:, 2:11], demo["state"][:3, :9])
    np.testing.assert_array_equal(x[:, 11:], emb[3:].expand(3, 2))
    xs, _ = suite_dataset([demo], None, history=1, obs_mode="state")
    np.testing.assert_array_equal(xs, demo["state"][:3])


def test_trifinger_eval_long_format_goal_conditioned_and_resumable(tmp_path):
    import pandas as pd

    from spa_lite.embodied import trifinger_eval

    demos = collect_demos("move-cube", n=2, size=None, root=tmp_path / "demos", progress=False)
    assert len(demos) == 2 and demos[0]["state"].shape == (11, 19)
    kw = dict(tasks=["move-cube"], demos=2, episodes=2, seeds=[100], epochs=2, eval_every=0, score="last", workers=1)
    out = tmp_path / "run"
    df = trifinger_eval.run_trifinger(trifinger_eval.TriFingerEvalConfig(obs_mode="state", **kw), out,
                                      demo_root=tmp_path / "demos", progress=False)
    row = df.iloc[0]
    assert (row.benchmark, row.suite, row.task, row.method, row.scale) == ("trifinger", "trifinger-lite",
                                                                          "move-cube", "state-oracle", "0-100")
    eps = pd.read_csv(out / "episodes.csv")
    assert list(eps.columns) == ["task", "method", "seed", "episode", "episode_seed", "scaled_success", "return",
                                 "score"]
    np.testing.assert_allclose(eps.score, 100 * eps.scaled_success)
    assert row.value == pytest.approx(eps.score.mean())
    again = trifinger_eval.run_trifinger(trifinger_eval.TriFingerEvalConfig(obs_mode="state", **kw), out,
                                         demo_root=tmp_path / "demos", progress=False)
    assert again.equals(df)
    rec = json.loads((out / "pairs" / "move-cube__seed100.json").read_text())
    assert rec["params"]["bc"] == {"hidden": 2000, "layers": 2, "batchnorm": False, "last_layer_scale": 1.0,
                                   "fused_adam": True}
    assert rec["params"]["lr"] == 1e-4 and rec["params"]["batch_size"] == 32 and rec["bc"]["in_dim"] == 19
    # pixels: the 8x8 control's [CLS] (192) + the 9 fingertip coordinates + the goal frame's [CLS] (192), no history
    cfg = trifinger_eval.TriFingerEvalConfig(encoder="control:pixels8", **{**kw, "episodes": 1})
    trifinger_eval.run_trifinger(cfg, tmp_path / "pix", demo_root=tmp_path / "demos", progress=False)
    rec = json.loads((tmp_path / "pix" / "pairs" / "move-cube__seed100.json").read_text())
    assert rec["bc"]["in_dim"] == 192 + 9 + 192 and rec["bc"]["samples"] == 2 * 10


def test_protocol_epochs_per_task_and_bad_input(capsys):
    from spa_lite.embodied import trifinger_eval
    from spa_lite.embodied.cortexbench_eval import SuiteEvalConfig

    paper = trifinger_eval.TriFingerEvalConfig.from_budget("paper")
    assert [paper.epochs_for(t) for t in paper.tasks] == [100, 1000]
    assert [paper.eval_every_for(t) for t in paper.tasks] == [5, 25] and paper.score == "max"
    default = trifinger_eval.TriFingerEvalConfig.from_budget("default")
    assert [default.epochs_for(t) for t in default.tasks] == [100, 100] and default.score == "last"
    assert (default.demos, default.episodes, default.history) == (100, 25, 1)
    with pytest.raises(ValueError, match="epochs=None.*suite='dmc'"):
        SuiteEvalConfig(suite="dmc", epochs=None)
    for argv, expected in [(["--tasks", "push"], "task='push'"), (["--budget", "huge"], "budget='huge'"),
                           (["--horizon", "7"], "horizon=7")]:
        assert trifinger_eval.main(argv + ["--out", "/nonexistent/never"]) == 2
        assert expected in capsys.readouterr().err, argv


def test_embodied_cli_runs_the_trifinger_suite_into_the_vc1_summary(tmp_path, capsys):
    from spa_lite.embodied.__main__ import main
    from spa_lite.utils.io import read_json

    argv = ["--suite", "trifinger", "--encoder", "control:pixels8", "--budget", "smoke", "--no-ceiling",
            "--episodes", "1", "--workers", "1", "--out", str(tmp_path / "o"), "--demo-root", str(tmp_path / "d")]
    assert main(argv) == 0
    s = read_json(tmp_path / "o" / "vc1.json")
    m = s["methods"]["control-pixels8"]
    assert m["tasks"] == ["trifinger/reach-cube"] and not m["complete"] and "partial: 1 of 14" in m["label"]
    assert (tmp_path / "o" / "trifinger" / "control-pixels8" / "pairs" / "reach-cube__seed100.json").exists()
    top = read_json(tmp_path / "o" / "trifinger" / "result.json")  # the comparison keeps each method's parameters
    assert top["params"]["control-pixels8"]["encoder"] == "control:pixels8" and top["params"]["control-pixels8"][
        "tasks"] == ["reach-cube"]
    assert "TF" in capsys.readouterr().out
