"""The lookahead demo expert (an actor plus a shooting search in the simulator): exact snapshots, the search's
choice rule, and the card entry that pairs it with the actor alone."""
import dataclasses
import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from spa_lite.embodied.lookahead import Lookahead, LookaheadExpert  # noqa: E402


class Line:
    """A toy simulator: x moves by the action; reward −|x − 1|; stepping onto x ≥ ``cliff`` ends the episode
    early with reward ``cliff_reward`` (so a search that ranked by reward alone would jump off)."""

    def __init__(self, horizon=10, cliff=None, cliff_reward=100.0):
        self.horizon, self.cliff, self.cliff_reward = horizon, cliff, cliff_reward
        self.x, self.t = 0.0, 0

    def reset(self, seed=0):
        self.x, self.t = 0.0, 0
        return np.array([self.x], np.float32)

    def state(self):
        return np.array([self.x], np.float32)

    def snapshot(self):
        return self.x, self.t

    def restore(self, snap):
        self.x, self.t = snap

    def step(self, a):
        self.x += float(np.asarray(a).reshape(-1)[0])
        self.t += 1
        if self.cliff is not None and self.x >= self.cliff:
            return self.state(), self.cliff_reward, True, {}
        return self.state(), -abs(self.x - 1.0), self.t >= self.horizon, {}


def _episode(env, act, seed=3):
    s, done, ret = env.reset(seed), False, 0.0
    while not done:
        s, r, done, _ = env.step(act(s))
        ret += r
    return ret


def test_search_beats_its_actor_and_ranks_an_early_end_below_any_full_episode():
    """An actor that stands still earns −1 a step; the search moves towards x = 1 (the best return a step
    can reach is 0). With a cliff at 0.3 paying +100 and ending the episode, the search never steps off it."""
    still = lambda s: np.zeros(1, np.float32)  # noqa: E731
    env = Line(horizon=10)
    plan = LookaheadExpert(env, still, Lookahead(candidates=16, horizon=3, sigma=0.5))
    plan.reset(3)
    assert _episode(env, still) == pytest.approx(-10.0)
    assert _episode(env, plan.act) > -6.0 and plan.overrides > 0
    cliff = Line(horizon=10, cliff=0.3)
    plan = LookaheadExpert(cliff, still, Lookahead(candidates=16, horizon=3, sigma=0.5))
    plan.reset(3)
    _episode(cliff, plan.act)
    assert cliff.t == 10  # ran its horizon: no candidate ending early was chosen before the last step


def test_ties_keep_the_actors_action_and_a_seed_fixes_the_search():
    """σ = 0 makes every candidate the actor's action: nothing is overridden. The same episode seed gives the
    same actions; another seed other candidates."""
    env = Line(horizon=6)
    act = lambda s: np.full(1, 0.2, np.float32)  # noqa: E731
    plan = LookaheadExpert(env, act, Lookahead(candidates=5, horizon=2, sigma=0.0))
    plan.reset(0)
    _episode(env, plan.act)
    assert plan.overrides == 0 and plan.steps == 6

    def actions(seed):
        e = Line(horizon=6)
        p = LookaheadExpert(e, lambda s: np.zeros(1, np.float32), Lookahead(candidates=4, horizon=2, sigma=0.3))
        p.reset(seed)
        s, done, out = e.reset(), False, []
        while not done:
            a = p.act(s)
            out.append(float(a[0]))
            s, _, done, _ = e.step(a)
        return out

    assert actions(1) == actions(1) and actions(1) != actions(2)


def test_settings_and_env_are_checked_naming_the_parameter():
    with pytest.raises(ValueError, match="candidates"):
        Lookahead(candidates=0)
    with pytest.raises(ValueError, match="sigma"):
        Lookahead(sigma=-0.1)
    with pytest.raises(TypeError, match="snapshot"):
        LookaheadExpert(object(), lambda s: s)


@pytest.mark.parametrize("suite,task", [("adroit", "pen"), ("dmc", "finger-spin")])
def test_snapshot_restore_is_exact_in_mujoco(suite, task):
    """A search whose candidates are all the actor's own action (σ = 0) snapshots and restores the simulator
    at every step, rolling it forward in between: the executed episode must still be the actor's, bit for bit
    (MuJoCo's solver warm start included: without it, pen's episodes part after 9 steps)."""
    pytest.importorskip("gymnasium_robotics" if suite == "adroit" else "dm_control")
    from spa_lite.embodied import experts

    actor = experts.load_expert(suite, task)
    with experts.expert_suite(suite).make_env(task, 60 if suite == "adroit" else 120) as env:
        def states(act):
            s, done, out = env.reset(2_000_005), False, []
            while not done:
                out.append(s.copy())
                s, _, done, _ = env.step(act(s))
            return np.stack(out)

        plan = LookaheadExpert(env, actor, Lookahead(candidates=2, horizon=3, sigma=0.0))
        plan.reset(1)
        np.testing.assert_array_equal(states(actor), states(plan.act))


def test_lookahead_card_pairs_the_search_with_the_actor_on_the_cards_starts(tmp_path):
    """``experts lookahead``: a = the actor alone replays its card's first starts, b = the search; with σ = 0
    the two are the same episodes (no discordant start, no override). --dry-run leaves the card as it was, other
    settings than the demos' are refused without it, and the demos' search replays the card's own first start."""
    import json
    import shutil

    pytest.importorskip("gymnasium_robotics")
    from spa_lite.embodied import experts

    shutil.copytree(experts.expert_dir("adroit", "pen"), tmp_path / "adroit" / "pen")
    before = (tmp_path / "adroit" / "pen" / "card.json").read_text()
    assert experts.main(["lookahead", "--suite", "adroit", "--task", "pen", "--out", str(tmp_path), "--episodes", "2",
                         "--candidates", "2", "--horizon", "2", "--sigma", "0",
                         "--dry-run", "--no-progress"]) == 0
    assert (tmp_path / "adroit" / "pen" / "card.json").read_text() == before
    entry = experts.lookahead_card("adroit", "pen", Lookahead(candidates=2, horizon=2, sigma=0.0), tmp_path, 2,
                                   progress=False, write=False)
    p = entry["paired_vs_actor"]
    assert p["episodes"] == 2 and p["b_only"] == p["a_only"] == 0 and p["return_difference"] == 0.0
    assert entry["evaluation"]["override_fraction"] == 0.0 and entry["settings"]["candidates"] == 2
    np.testing.assert_allclose(p["return_mean_a"], np.mean(json.loads(before)["evaluation"]["returns"][:2]), atol=0.05)
    # the card records only the search the demos run: other settings are refused unless dry
    assert experts.main(["lookahead", "--suite", "adroit", "--task", "pen", "--out", str(tmp_path), "--episodes", "1",
                         "--sigma", "0", "--no-progress"]) == 2
    assert (tmp_path / "adroit" / "pen" / "card.json").read_text() == before
    entry = experts.lookahead_card("adroit", "pen", experts.demo_lookahead("adroit", "pen"), tmp_path, 1,
                                   progress=False)
    card = json.loads((tmp_path / "adroit" / "pen" / "card.json").read_text())
    assert card["lookahead"] == json.loads(json.dumps(entry)) and card["evaluation"] == json.loads(before)["evaluation"]
    shipped = json.loads(before)["lookahead"]["evaluation"]["returns"][0]
    assert entry["evaluation"]["returns"][0] == pytest.approx(shipped, abs=0.05)  # the card's first start, replayed


def test_demo_experts_plan_where_named_and_their_ids_say_so(monkeypatch):
    """Pen's and finger-spin's demo experts plan (their actors stay below the tasks' usual level); the others
    roll out the actor alone. Another search is another expert id, so its demos never share a cache file."""
    pytest.importorskip("dm_control")
    from spa_lite.embodied import dmc, experts

    assert experts.demo_lookahead("dmc", "finger-spin") == dmc.LOOKAHEAD["finger-spin"]
    assert experts.demo_lookahead("dmc", "walker-walk") is None and experts.demo_lookahead("adroit", "relocate") is None
    assert experts.demo_lookahead("adroit", "pen") is not None
    before = dmc.expert_id("finger-spin")
    monkeypatch.setitem(dmc.LOOKAHEAD, "finger-spin", Lookahead(candidates=4, horizon=10, sigma=0.3))
    assert dmc.expert_id("finger-spin") != before and len(before) == 12
    monkeypatch.delitem(dmc.LOOKAHEAD, "finger-spin")
    from spa_lite.utils.hashing import file_sha1
    from spa_lite.embodied.expert_actor import actor_path

    assert dmc.expert_id("finger-spin") == file_sha1(actor_path("dmc", "finger-spin"))  # the actor alone: as before


def test_every_planning_demo_expert_has_its_search_on_its_card():
    """The card's ``lookahead`` entry is the search the demos run (not another one read once), and every task
    whose demos plan carries one: the experts table reports what made the demos."""
    import json

    from spa_lite.embodied import experts

    for suite in experts.SUITES:
        for task in experts._tasks(suite):
            path = experts.expert_dir(suite, task) / "card.json"
            if not path.exists():
                continue
            la, card = experts.demo_lookahead(suite, task), json.loads(path.read_text())
            if la is None:
                assert "lookahead" not in card, (suite, task)
            else:
                assert card.get("lookahead", {}).get("settings") == dataclasses.asdict(la), (suite, task)


def test_planned_demos_are_labelled_with_the_action_executed(monkeypatch):
    """A planning expert's demo: replaying its labels from the same start reproduces its states exactly (the label
    is the action the env executed, not the actor's), and the search did change some of them."""
    pytest.importorskip("dm_control")
    pytest.importorskip("gymnasium_robotics")
    from spa_lite.embodied import adroit, dmc
    from spa_lite.embodied.expert_actor import load_actor

    monkeypatch.setitem(dmc.LOOKAHEAD, "finger-spin", Lookahead(candidates=2, horizon=2, sigma=0.3))
    (demo,) = dmc.collect_demos("finger-spin", n=1, size=None, root=None, progress=False)
    actor = load_actor("dmc", "finger-spin")
    with dmc.DMCEnv("finger-spin") as env:
        s, states = env.reset(demo["episode_seed"]), []
        for a in demo["actions"]:
            states.append(s)
            s, *_ = env.step(a)
    np.testing.assert_array_equal(np.stack(states), demo["state"])
    assert any(not np.array_equal(actor(x), a) for x, a in zip(demo["state"], demo["actions"]))
    with adroit.AdroitEnv("pen") as env:
        expert = adroit.PenExpert(env, adroit.PenSettings(lookahead=Lookahead(candidates=2, horizon=2, sigma=0.1)))
        ep = adroit.run_expert_episode(env, 1_000_003, None, expert)
        s, states = env.reset(1_000_003), []
        for a in ep["actions"]:
            states.append(s)
            s, *_ = env.step(a)
    np.testing.assert_array_equal(np.stack(states), ep["state"])
    assert any(not np.array_equal(expert.actor(x), a) for x, a in zip(ep["state"], ep["actions"]))
