"""DAgger distillation of relocate's script into a learnable MLP expert (spa_lite.embodied.distill)."""
import json

import numpy as np
import pytest
import torch

from spa_lite.embodied.adroit import AdroitEnv, RelocateExpert
from spa_lite.embodied.distill import DaggerSettings, distill, fit_student, labelled_episode, ship_distilled
from spa_lite.embodied.expert_actor import ExpertActor

TINY = DaggerSettings(rounds=2, teacher_episodes=2, episodes_per_round=1, epochs=2, select_episodes=1,
                      hidden=(16, 16))


def test_labels_are_the_teachers_clean_action_at_every_visited_state():
    with AdroitEnv("relocate", horizon=15) as env:
        teacher = RelocateExpert(env)
        s, y, _ = labelled_episode(env, teacher, 3_500_000, act=None, sigma=0.05)
        again = labelled_episode(env, teacher, 3_500_000, act=None, sigma=0.05)
        clean = labelled_episode(env, teacher, 3_500_000, act=None, sigma=0.0)
        zero = labelled_episode(env, teacher, 3_500_000, act=lambda o: np.zeros(env.action_dim, np.float32))
        np.testing.assert_array_equal(np.stack([teacher.act(x) for x in s]), y)
    assert s.shape == (15, 39) and y.shape == (15, 30)
    np.testing.assert_array_equal(again[0], s)  # the DART noise is a function of the episode seed
    assert not np.allclose(clean[0][-1], s[-1], atol=1e-4)  # ... and moves the episode off the clean path
    assert not np.allclose(zero[0][-1], clean[0][-1], atol=1e-3)  # the acting policy drives, the teacher labels


def test_the_folded_student_is_the_standardised_network_it_was_fitted_as():
    """The shipped layout folds (s - mean) / std into the first layer; an actor read back from it must fit the
    data as training left it: a student fitted on a linear map of the state recovers it far better than chance."""
    rng = np.random.default_rng(0)
    x = (rng.standard_normal((512, 5)) * [1, 10, 0.1, 3, 50] + [0, 5, -2, 100, 0]).astype(np.float32)
    w = rng.standard_normal((5, 2)).astype(np.float32)
    y = np.tanh(((x - x.mean(0)) / x.std(0)) @ w * 0.5).astype(np.float32)
    fit = fit_student(x, y, DaggerSettings(epochs=200, hidden=(32,)), 0)
    actor = ExpertActor(fit["state_dict"], {"state_dim": 5, "action_dim": 2, "net_arch": [32]})
    pred = np.stack([actor(s) for s in x[:64]])
    assert np.mean((pred - y[:64]) ** 2) < 0.05 * np.var(y) and fit["loss"] < 0.05 * np.var(y)
    again = fit_student(x, y, DaggerSettings(epochs=200, hidden=(32,)), 0)
    for k, v in fit["state_dict"].items():  # seeded by the round: the same fit twice
        torch.testing.assert_close(again["state_dict"][k], v, rtol=0, atol=0)


def test_distill_resumes_round_by_round_and_refuses_other_settings(tmp_path):
    one = distill("relocate", DaggerSettings(**{**TINY.__dict__, "rounds": 1}), tmp_path / "a", progress=False)
    assert [r["round"] for r in one["rounds"]] == [0] and one["rounds"][0]["acting"] == "teacher + DART"
    with pytest.raises(ValueError, match="holds a distillation with other settings"):
        distill("relocate", DaggerSettings(**{**TINY.__dict__, "epochs": 3}), tmp_path / "a", progress=False)
    import shutil

    shutil.copytree(tmp_path / "a", tmp_path / "b")
    meta = tmp_path / "b" / "adroit" / "relocate-dagger" / "meta.json"
    m = json.loads(meta.read_text())
    m["settings"]["rounds"] = 2
    meta.write_text(json.dumps(m))
    resumed = distill("relocate", TINY, tmp_path / "b", progress=False)  # round 0 read back, round 1 run
    fresh = distill("relocate", TINY, tmp_path / "c", progress=False)
    assert [r["round"] for r in resumed["rounds"]] == [0, 1] and resumed["rounds"][1]["acting"] == "student"
    assert resumed["rounds"][1]["samples"] == 3 * 200  # two teacher episodes, then one student episode
    for a, b in zip(resumed["rounds"], fresh["rounds"]):
        assert {k: v for k, v in a.items() if k != "cpu_s"} == {k: v for k, v in b.items() if k != "cpu_s"}
    with pytest.raises(ValueError, match="task='pen'.*allowed: 'relocate'"):
        distill("pen", TINY, tmp_path / "d", progress=False)
    with pytest.raises(ValueError, match="rounds=0"):
        distill("relocate", DaggerSettings(rounds=0), tmp_path / "e", progress=False)


def test_a_shipped_student_has_a_card_and_replays_it(tmp_path):
    res = distill("relocate", TINY, tmp_path / "work", progress=False)
    card = ship_distilled("relocate", res, tmp_path / "out", episodes=20)
    d = tmp_path / "out" / "adroit" / "relocate"
    assert {p.name for p in d.iterdir()} >= {"actor.pt", "card.json", "curve.csv", "curve.png"}
    ev = card["evaluation"]
    assert ev["episodes"] == 20 and len(ev["returns"]) == 20 and 0 <= ev["teacher_success_rate"] <= 1
    assert card["best_round"] in (0, 1) and card["dagger"]["rounds"] == 2 and card["net_arch"] == [16, 16]
    from spa_lite.embodied.expert_actor import load_actor, run_policy

    with AdroitEnv("relocate") as env:
        again = run_policy(env, load_actor("adroit", "relocate", tmp_path / "out"), [2_000_000, 2_000_001])
    np.testing.assert_allclose(again["returns"], ev["returns"][:2], atol=0.01)


def test_the_shipped_relocate_student_replays_its_card_and_is_relocates_demo_expert():
    """data/experts/adroit/relocate: the DAgger student reproduces the first evaluation episodes of its card, meets
    the rule on at least 80 % of the card's 50 starts (measured: 92 %, the script 88 % on the same starts), and is
    what relocate's demos now come from (its id names the actor's bytes)."""
    from spa_lite.embodied import adroit, experts
    from spa_lite.embodied.expert_actor import load_actor, run_policy

    assert adroit.relocate_student_shipped(), "no relocate student under data/experts/adroit/relocate"
    card = experts.read_card("adroit", "relocate")
    ev = card["evaluation"]
    assert ev["episodes"] == 50 and ev["success_rate"] >= 0.8 and card["algorithm"].startswith("DAgger")
    assert len(card["rounds"]) == card["dagger"]["rounds"] and card["cpu_s"] > 0
    with AdroitEnv("relocate") as env:
        again = run_policy(env, load_actor("adroit", "relocate"), [2_000_000 + k for k in range(2)])
        assert isinstance(adroit.make_expert(env), adroit.RelocateStudent)
    np.testing.assert_allclose(again["returns"], ev["returns"][:2], atol=0.05)
    assert adroit.expert_dart("relocate") == adroit.StudentSettings().dart


def test_the_distill_cli_refuses_bad_input_naming_it(capsys):
    from spa_lite.embodied import experts

    for argv, expected in [(["distill", "--suite", "dmc", "--task", "reacher-easy"], "suite='dmc'"),
                           (["distill", "--task", "pen"], "task='pen'"),
                           (["distill", "--dagger.rounds", "0"], "rounds=0"),
                           (["distill", "--episodes", "5"], "episodes=5")]:
        assert experts.main(argv) == 2, argv
        assert expected in capsys.readouterr().err, argv
