"""Adroit (CortexBench's pen / relocate on gymnasium-robotics v1): camera, determinism, horizons, end and success rules."""
import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
pytest.importorskip("gymnasium_robotics")

from spa_lite.embodied.adroit import (ADROIT_TASKS, CAMERA, PEN_DROP_Z, AdroitEnv, episode_success,  # noqa: E402
                                      resolve_adroit_task)
from spa_lite.embodied.vc1 import SUITES  # noqa: E402


def test_tasks_match_the_protocol_and_the_vc1_suite():
    assert tuple(ADROIT_TASKS) == SUITES["adroit"].tasks
    pen, rel = ADROIT_TASKS["pen"], ADROIT_TASKS["relocate"]
    assert (pen.horizon, pen.success_steps, pen.proprio_dim, pen.drop_ends) == (100, 20, 24, True)
    assert (rel.horizon, rel.success_steps, rel.proprio_dim, rel.drop_ends) == (200, 25, 30, False)
    for t in ADROIT_TASKS.values():
        assert resolve_adroit_task(t.cortexbench) is t and resolve_adroit_task(t.gym_id) is t


def test_unknown_task_fails_listing_the_valid_ones():
    for call in (lambda: AdroitEnv("door"), lambda: resolve_adroit_task("door"), lambda: episode_success(3, "door")):
        with pytest.raises(ValueError) as e:
            call()
        assert "task='door'" in str(e.value) and "pen" in str(e.value) and "relocate" in str(e.value)


def test_success_rule_is_more_than_the_threshold():
    assert not episode_success(20, "pen") and episode_success(21, "pen")
    assert not episode_success(25, "relocate") and episode_success(26, "relocate")
    with pytest.raises(ValueError, match="goal_steps"):
        episode_success(101, "pen")


@pytest.mark.parametrize("task", ["pen", "relocate"])
def test_same_seed_same_rollout_and_the_camera_renders(task):
    def rollout(seed):
        rng = np.random.default_rng(7)
        with AdroitEnv(task, horizon=15) as env:
            obs = [env.reset(seed)]
            frames = [env.render(64)]
            done = False
            while not done:
                s, _, done, info = env.step(rng.uniform(-1, 1, env.action_dim))
                obs.append(s)
            frames.append(env.render(64))
            assert env.t == 15 and info["t"] == 15 and env.proprio().shape == (ADROIT_TASKS[task].proprio_dim,)
            np.testing.assert_array_equal(env.proprio(), s[: ADROIT_TASKS[task].proprio_dim])
            with pytest.raises(RuntimeError, match="episode is over"):
                env.step(np.zeros(env.action_dim))
        return np.stack(obs), np.stack(frames)

    a, fa = rollout(3)
    b, fb = rollout(3)
    c, _ = rollout(4)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(fa, fb)
    assert not np.array_equal(a, c)  # another seed: another goal / object placement
    assert fa.shape == (2, 64, 64, 3) and fa.dtype == np.uint8
    assert fa[0].std() > 10  # a scene, not a blank frame
    assert not np.array_equal(fa[0], fa[1])  # the hand moved in view


def test_vil_camera_is_upright_and_sees_the_table():
    with AdroitEnv("relocate") as env:
        env.reset(0)
        img = env.render(96).astype(float)
        cam = env.model.camera(CAMERA)
        np.testing.assert_allclose(cam.pos, [0, -1.2, 1.2], atol=1e-6)  # CortexBench's vil_camera pose
    # the (bright) table fills the lower part of the frame and the sky/background the top rows
    assert img[:10].mean() < img[60:].mean()


def _lower_object(env, dz: float) -> None:
    """Move the object down by ``dz`` m through whichever of its slide joints points along world z."""
    import mujoco

    body = env._env.obj_body_id
    for name in ("OBJTx", "OBJTy", "OBJTz"):
        adr = env.model.joint(name).qposadr[0]
        z0 = env.data.xpos[body][2]
        env.data.qpos[adr] += 0.01
        mujoco.mj_forward(env.model, env.data)
        slope = (env.data.xpos[body][2] - z0) / 0.01
        env.data.qpos[adr] -= 0.01
        if abs(slope) > 0.5:
            env.data.qpos[adr] -= dz / slope
            env.data.qvel[:] = 0
            mujoco.mj_forward(env.model, env.data)
            return
    raise AssertionError("no slide joint of the object moves it along z")


def test_pen_drop_ends_the_episode_as_v0_and_relocate_runs_its_horizon():
    with AdroitEnv("pen") as env:
        env.reset(0)
        assert env.horizon == 100
        _, _, done, info = env.step(np.zeros(env.action_dim))
        assert not done and not info["dropped"]
        _lower_object(env, env.data.xpos[env._env.obj_body_id][2] - PEN_DROP_Z + 0.02)  # just below the drop line
        _, _, done, info = env.step(np.zeros(env.action_dim))
        assert info["dropped"] and done
    with AdroitEnv("relocate") as env:
        env.reset(0)
        _lower_object(env, 0.5)  # a fallen ball does not end relocate
        _, _, done, info = env.step(np.zeros(env.action_dim))
        assert not done and not info["dropped"] and env.horizon == 200


def test_gym_adapter_runs_v1s_horizon_through_a_drop():
    """The RL experts' env: v1's time structure (truncated at the horizon, never terminated, not even by a drop,
    which costs v1's −5 a step instead); the evaluation env still ends at the drop."""
    from spa_lite.embodied.adroit import make_gym_env

    g = make_gym_env("pen", seed=7)
    o0, _ = g.reset()
    assert g.observation_space.contains(o0) and g.action_space.shape == (24,)
    flags = []
    for _ in range(100):
        flags.append(g.step(np.zeros(24, np.float32))[2:4])
        if any(flags[-1]):
            break
    assert flags[-1] == (False, True) and len(flags) == 100  # the zero action holds the pen for 100 steps
    g.reset()
    _lower_object(g.env, g.env.data.xpos[g.env._env.obj_body_id][2] - PEN_DROP_Z + 0.02)
    _, r, terminated, truncated, info = g.step(np.zeros(24, np.float32))
    assert not terminated and not truncated and info["dropped"] and info["success"] is False and r < -4
    assert np.array_equal(g.reset(seed=0)[0], o0)  # reset(seed=k) restarts the count: seed 7 + 0


def test_experts_cli_trains_and_ships_a_pen_sac_expert_with_its_success_rate(tmp_path, capsys):
    """``experts train --suite adroit`` (a few hundred random-exploration steps: the pipeline, not the skill)
    writes a card whose success rate and drop rate are those its shipped actor replays; bad names fail."""
    from spa_lite.embodied import experts

    work, out = tmp_path / "work", tmp_path / "out"
    assert experts.main(["train", "--suite", "adroit", "--task", "pen", "--steps", "300", "--eval-every", "150",
                         "--work", str(work), "--out", str(out), "--no-progress"]) == 0
    card = experts.read_card("adroit", "pen", out)
    ev = card["evaluation"]
    assert card["steps"] == 300 and card["horizon"] == 100 and ev["episodes"] == 20
    assert set(ev) >= {"success_rate", "successes", "drop_rate"} and ev["successes"] == round(20 * ev["success_rate"])
    again = experts.evaluate_episodes(experts.load_expert("adroit", "pen", out), "pen", episodes=3, progress=False)
    np.testing.assert_allclose(again["returns"], ev["returns"][:3], atol=0.05)
    curve = __import__("pandas").read_csv(out / "adroit" / "pen" / "curve.csv")
    assert list(curve["step"]) == [150, 300] and {"success_rate", "drop_rate"} <= set(curve.columns)
    assert list(curve["episodes"]) == [experts.CURVE_EPISODES_SUITE["adroit"]] * 2
    capsys.readouterr()
    for argv, expected in [(["train", "--suite", "adroit", "--task", "walker-walk"], "task='walker-walk'"),
                           (["train", "--suite", "gym", "--task", "pen"], "suite='gym'")]:
        assert experts.main(argv) == 2
        assert expected in capsys.readouterr().err, argv


def _clean_expert(env):
    from dataclasses import replace

    from spa_lite.embodied.adroit import RelocateExpert, RelocateScript

    return RelocateExpert(env, replace(RelocateScript(), dart=0.0))


def test_relocate_expert_relocates_the_ball():
    from spa_lite.embodied.adroit import expert_id, run_expert_episode

    with AdroitEnv("relocate") as env:
        expert = _clean_expert(env)  # the expert itself, without the demos' DART noise
        eps = [run_expert_episode(env, 1_000_000 + k, None, expert) for k in range(4)]
        env.reset(1_000_000)
        passive = 0
        for _ in range(env.horizon):  # doing nothing never meets the rule
            passive = env.step(np.zeros(env.action_dim))[3]["goal_steps"]
    # measured: 56, 42, 76, 52 goal steps (the rule needs > 25); 90 % of 30 seeds succeed (module docstring)
    assert sum(e["success"] for e in eps) >= 3 and passive == 0
    assert all(e["actions"].shape == (200, 30) and np.abs(e["actions"]).max() <= 1 and e["dart"] == 0 for e in eps)
    with AdroitEnv("relocate") as env2:
        again = run_expert_episode(env2, 1_000_000, None, _clean_expert(env2))
    np.testing.assert_array_equal(again["actions"], eps[0]["actions"])  # deterministic
    assert len(expert_id("relocate")) == 12


def test_pen_without_its_shipped_actor_is_refused_naming_the_fix(monkeypatch, tmp_path):
    from spa_lite.embodied import adroit

    monkeypatch.setattr(adroit, "_pen_actor_path", lambda out=None: tmp_path / "missing" / "actor.pt")
    assert adroit.expert_tasks() == ("relocate",)
    with pytest.raises(ValueError, match="task='pen': no pen expert shipped.*experts train --suite adroit"):
        adroit.expert_id("pen")


def test_shipped_pen_expert_replays_its_card_and_beats_the_zero_action_floor():
    """The shipped SAC pen expert, loaded without SB3, reproduces the first 3 evaluation episodes of its card
    (return and success), its card is complete, and its success rate is above the zero action's floor
    (2 of 50 starts, README)."""
    from spa_lite.embodied import experts
    from spa_lite.embodied.adroit import PenExpert, PenSettings, expert_id, expert_tasks, run_expert_episode

    assert "pen" in expert_tasks(), "no pen expert under data/experts/adroit/pen"
    card = experts.read_card("adroit", "pen")
    ev = card["evaluation"]
    assert ev["episodes"] >= 20 and len(ev["returns"]) == ev["episodes"] and card["cpu_s"] > 0
    assert ev["success_rate"] >= 0.2 and card["versions"]["gymnasium-robotics"]
    again = experts.evaluate_episodes(experts.load_expert("adroit", "pen"), "pen", episodes=3, progress=False)
    np.testing.assert_allclose(again["returns"], ev["returns"][:3], atol=0.05)
    with AdroitEnv("pen") as env:
        actor = PenSettings(lookahead=None)  # the actor alone (its demos add a search: tests/test_lookahead.py)
        ep = run_expert_episode(env, 1_000_000, None, PenExpert(env, actor))
        ep2 = run_expert_episode(env, 1_000_000, None, PenExpert(env, actor))
    np.testing.assert_array_equal(ep["actions"], ep2["actions"])  # deterministic, Markov in the 45-D state
    assert ep["actions"].shape[1] == 24 and len(expert_id("pen")) == 12


def test_paired_outcomes_match_a_hand_count():
    """Two experts on the same 6 starts: b wins starts 0, 1, 2 and loses start 5, so McNemar's exact p is the
    two-sided binomial of 3 of 4 at 1/2 (10/16 = 0.625); the returns' mean difference is hand-computed."""
    from spa_lite.embodied.experts import paired_outcomes

    a = {"returns": [0, 0, 0, 5, 5, 5], "success": [0, 0, 0, 1, 1, 1], "dropped": [1, 1, 0, 0, 0, 0]}
    b = {"returns": [4, 4, 4, 5, 5, 1], "success": [1, 1, 1, 1, 1, 0], "dropped": [0, 0, 0, 0, 0, 1]}
    out = paired_outcomes(a, b)
    assert (out["successes_a"], out["successes_b"], out["both"], out["b_only"], out["a_only"]) == (3, 5, 2, 3, 1)
    assert out["mcnemar_exact_p"] == pytest.approx(0.625) and (out["drops_a"], out["drops_b"]) == (2, 1)
    assert out["return_difference"] == pytest.approx((12 - 4) / 6)
    from scipy.stats import wilcoxon

    assert out["return_wilcoxon_p"] == pytest.approx(wilcoxon([4, 4, 4, 0, 0, -4]).pvalue)  # b − a, zeros dropped
    with pytest.raises(ValueError, match=r"b\['success'\] has shape \(1,\)"):
        paired_outcomes(a, {**b, "success": [1]})
    same = paired_outcomes(a, a)
    assert same["mcnemar_exact_p"] == 1.0 and same["return_wilcoxon_p"] == 1.0 and same["b_only"] == 0
    with pytest.raises(ValueError, match="the same starts"):
        paired_outcomes(a, {"returns": [1.0]})


def test_experts_compare_cli_pairs_two_experts_on_their_cards_starts(tmp_path, capsys):
    """``experts compare``: --out's expert is a and --against's is b, each replaying its own card's first
    starts; an expert against itself has no discordant start; the saved JSON is what it printed; a missing
    --against is refused naming it."""
    import json

    from spa_lite.embodied import experts

    first = Path(__file__).resolve().parents[1] / "data" / "reported" / "experts_pen_v1"  # the first pen expert, kept as an experts folder
    save = tmp_path / "cmp.json"
    assert experts.main(["compare", "--suite", "adroit", "--task", "pen", "--against", str(first),
                         "--episodes", "2", "--save", str(save), "--no-progress"]) == 0
    got = json.loads(save.read_text())
    assert json.loads(capsys.readouterr().out) == got and got["episodes"] == 2
    for side, folder in (("a", experts.DEFAULT_OUT), ("b", first)):
        card = experts.read_card("adroit", "pen", folder)["evaluation"]["returns"][:2]
        assert got[f"return_mean_{side}"] == pytest.approx(np.mean(card), abs=0.05), side
    same = experts.compare_experts("adroit", "pen", first, first, episodes=2, progress=False)
    assert same["b_only"] == same["a_only"] == 0 and same["return_difference"] == 0.0
    assert experts.main(["compare", "--suite", "adroit", "--task", "pen"]) == 2
    assert "--against is required" in capsys.readouterr().err


def test_relocate_expert_is_markov_in_the_observation():
    """The script's action is a function of the 39-D observation only: no phase, timer or IK warm start carried
    over (the DAgger student distilled from it is an MLP of the observation by construction)."""
    from spa_lite.embodied.adroit import RelocateExpert

    with AdroitEnv("relocate") as a, AdroitEnv("relocate") as b, AdroitEnv("relocate") as c:
        ea, eb, ec = RelocateExpert(a), RelocateExpert(b), RelocateExpert(c)
        a.reset(1_000_002)
        for _ in range(70):  # well into the grasp: the fingers are closing
            a.step(ea())
        assert ea.info["grip"] > 0.5
        obs, act_a = a.state().copy(), ea()
        b.reset(1_000_002)  # the same episode at step 0 (open hand, no IK history): same observation, same action
        np.testing.assert_array_equal(eb.act(obs), act_a)
        c.reset(5)  # another episode (ball, target) altogether
        np.testing.assert_array_equal(ec.act(obs), act_a)
        # b brought to a's joint angles at rest (qvel = 0, another history): its own observation gives a's action
        b._env.set_state(a.data.qpos.copy(), np.zeros_like(a.data.qvel))
        obs_b = b._env._get_obs().astype(np.float32)  # (a's was computed before its last substep's integration)
        np.testing.assert_allclose(obs_b, obs, atol=2e-3)
        np.testing.assert_allclose(eb.act(obs_b), act_a, atol=0.05)
        np.testing.assert_array_equal(ea.act(a.state()), act_a)  # and asking again changes nothing
        # smooth, no hard switch: a 1e-4 nudge of the observation moves the action little
        rng = np.random.default_rng(0)
        for _ in range(3):
            nudged = a.state() + 1e-4 * rng.standard_normal(a.state_dim).astype(np.float32)
            assert np.abs(ea.act(nudged) - act_a).max() < 0.05


def test_privileged_state_bc_clearly_beats_a_random_policy():
    """BC on the 39-D state from 20 demos of relocate's expert (the shipped DAgger student; before it, the script's DART
    demos, whose numbers are below) with the suite's BC (BN MLP 256x3, 100 epochs) against
    uniform random actions, 4 unseen starts each: BC keeps the palm at the ball (mean palm-ball distance under half
    random's) and lifts the ball in the hand (> 4 cm up, palm within 10 cm) on some steps, which random never does
    (measured: BC's mean distance 0.05-0.14 m and 51 / 103 held steps in 2 of 4 episodes, one a success; random
    0.28-1.02 m, 0 held: it knocks the ball off the table)."""
    import torch

    from spa_lite.embodied.adroit import collect_demos
    from spa_lite.embodied.bc import BCConfig, train_bc
    from spa_lite.embodied.cortexbench_eval import get_suite, suite_dataset

    demos = collect_demos("relocate", n=20, size=None, seed=0, root=None, progress=False)
    x, y = suite_dataset(demos, None, history=1, obs_mode="state")
    assert get_suite("adroit").bc is None  # mujoco_vc's BC: BCConfig's defaults
    policy, _ = train_bc(x, y, BCConfig(epochs=100), seed=0, progress=False)
    policy.eval()
    rng = np.random.default_rng(0)

    def episode(act, seed):
        s, done, dist, held = env.reset(seed), False, [], 0
        z0 = env.data.xpos[env._env.obj_body_id][2]
        while not done:
            s, _, done, _ = env.step(act(s))
            dist.append(float(np.linalg.norm(s[30:33])))  # relocate's obs: palm - ball after the 30 joints
            held += int(env.data.xpos[env._env.obj_body_id][2] - z0 > 0.04 and dist[-1] < 0.1)
        return np.mean(dist), held

    with AdroitEnv("relocate") as env, torch.no_grad():
        bc = [episode(lambda s: policy(torch.as_tensor(s)[None])[0].numpy(), 100 + k) for k in range(4)]
        rnd = [episode(lambda s: rng.uniform(-1, 1, y.shape[1]), 100 + k) for k in range(4)]
    bc_dist, rnd_dist = np.mean([d for d, _ in bc]), np.mean([d for d, _ in rnd])
    assert bc_dist < 0.5 * rnd_dist, (bc, rnd)
    assert max(h for _, h in bc) > 10 and max(h for _, h in rnd) == 0, (bc, rnd)


def test_demos_carry_dart_noise_with_clean_labels(tmp_path):
    """DART: the env executes label + N(0, σ²) (drawn from the episode seed); the recorded label is the clean
    expert action of the recorded state; the σ is in the expert's id, the cache name and the demos' summary."""
    from spa_lite.embodied import adroit
    from spa_lite.embodied.adroit import (RelocateExpert, RelocateScript, demo_cache_path, demo_stats, expert_dart,
                                          expert_id, run_expert_episode)

    sigma = RelocateScript().dart  # the script's demos are DART demos (the shipped student's σ: expert_dart)
    assert 0 < sigma <= 0.1
    with AdroitEnv("relocate", horizon=30) as env:
        expert = RelocateExpert(env)
        ep = run_expert_episode(env, 1_000_003, None, expert)
        again = run_expert_episode(env, 1_000_003, None, RelocateExpert(env))
        clean = run_expert_episode(env, 1_000_003, None, _clean_expert(env))
        labels = np.stack([expert.act(s) for s in ep["state"]])
    np.testing.assert_array_equal(labels, ep["actions"])  # the labels: the expert at the visited states
    np.testing.assert_array_equal(again["state"], ep["state"])  # the noise is a function of the episode seed
    assert ep["dart"] == sigma and not np.allclose(clean["state"][-1], ep["state"][-1], atol=1e-3)
    path = demo_cache_path("/x", "relocate", None, 5, 0, expert_id("relocate"))
    assert path.name.endswith(f"-dart{expert_dart('relocate'):g}.npz")
    assert demo_cache_path("/x", "relocate", None, 5, 0, "x", dart=sigma).name.endswith(f"-dart{sigma:g}.npz")
    stats = demo_stats([{**ep, "attempt": 3}, {**again, "attempt": 7}])
    assert stats["dart"] == sigma and stats["attempts"] == 8 and stats["kept_fraction"] == 0.25
    assert "dart" in adroit._DEMO_SCALARS


def test_adroit_eval_long_format_resumable_with_proprio(tmp_path):
    import json

    import pandas as pd

    from spa_lite.embodied import adroit_eval
    from spa_lite.embodied.adroit import collect_demos

    demos = collect_demos("relocate", n=2, size=None, root=tmp_path / "demos", progress=False)
    assert all(d["success"] for d in demos) and "-success-" in next((tmp_path / "demos").iterdir()).name
    again = collect_demos("relocate", n=2, size=None, root=tmp_path / "demos", progress=False)  # from the cache
    assert [d["attempt"] for d in again] == [d["attempt"] for d in demos] and again[0]["dart"] == demos[0]["dart"]
    kw = dict(demos=2, episodes=2, seeds=[100], epochs=2, horizon=20, workers=1)
    out = tmp_path / "run"
    df = adroit_eval.run_adroit(adroit_eval.AdroitEvalConfig(obs_mode="state", **kw), out,
                                demo_root=tmp_path / "demos", progress=False)
    row = df.iloc[0]
    assert (row.benchmark, row.suite, row.task, row.method, row.scale) == ("adroit", "adroit-lite", "relocate",
                                                                          "state-oracle", "0-100")
    eps = pd.read_csv(out / "episodes.csv")
    assert list(eps.columns) == ["task", "method", "seed", "episode", "episode_seed", "goal_steps", "success",
                                 "return", "score"]
    assert row.value == pytest.approx(eps.score.mean()) and set(eps.score) <= {0.0, 100.0}
    again = adroit_eval.run_adroit(adroit_eval.AdroitEvalConfig(obs_mode="state", **kw), out,
                                   demo_root=tmp_path / "demos", progress=False)
    assert again.equals(df)
    # pixels: 3 fused frames of the 8x8 pixel control + relocate's 30 proprio dims
    cfg = adroit_eval.AdroitEvalConfig(encoder="control:pixels8", **{**kw, "episodes": 1, "horizon": 5})
    adroit_eval.run_adroit(cfg, tmp_path / "pix", demo_root=tmp_path / "demos", progress=False)
    rec = json.loads((tmp_path / "pix" / "pairs" / "relocate__seed100.json").read_text())
    assert rec["bc"]["in_dim"] == 3 * 192 + 30 and rec["params"]["horizon"] == 5


def test_adroit_eval_refuses_bad_input(capsys):
    from spa_lite.embodied import adroit_eval

    for argv, expected in [(["--tasks", "pen,door"], "task='door'"), (["--tasks", "door"], "task='door'"),
                           (["--budget", "huge"], "budget='huge'"), (["--horizon", "300"], "horizon=300")]:
        assert adroit_eval.main(argv + ["--out", "/nonexistent/never"]) == 2
        assert expected in capsys.readouterr().err, argv
    with pytest.raises(ValueError, match="demo_min_return"):
        adroit_eval.AdroitEvalConfig(demo_min_return=10)


def test_demo_cache_keeps_episodes_of_different_lengths(tmp_path):
    """A pen demo that drops the pen after meeting the rule is shorter than 100 steps: the cache pads and cuts back."""
    from spa_lite.embodied.demos import load_episode_arrays, save_episode_arrays

    rng = np.random.default_rng(0)
    demos = [{"actions": rng.normal(size=(t, 3)).astype(np.float32), "state": rng.normal(size=(t + 1, 5)),
              "episode_seed": k, "success": True} for k, t in enumerate((100, 73, 100))]  # T + 1 states, as TriFinger
    save_episode_arrays(tmp_path / "d.npz", demos, ("frames", "actions", "state"), {"episode_seed": int, "success": bool})
    back = load_episode_arrays(tmp_path / "d.npz", ("frames", "actions", "state"), {"episode_seed": int, "success": bool})
    assert [len(d["actions"]) for d in back] == [100, 73, 100]
    for d, e in zip(demos, back):
        np.testing.assert_array_equal(d["actions"], e["actions"])
        np.testing.assert_array_equal(d["state"], e["state"])
        assert e["episode_seed"] == d["episode_seed"] and "frames" not in e
