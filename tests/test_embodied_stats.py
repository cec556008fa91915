"""Embodied intervals (two-level bootstrap over seeds and episodes), paired differences, the
power the kit prints for its budgets, and bad input."""
import math

import numpy as np
import pandas as pd
import pytest

from spa_lite.embodied.budgets import BUDGETS, Budget, budget_power, get_budget, power_line
from spa_lite.embodied.stats import (EPISODE_COLUMNS, hierarchical_bootstrap, method_intervals, paired_episodes,
                                     paired_success_difference, resolvable_difference, success_interval)


def frame(outcomes: dict, method: str = "m") -> pd.DataFrame:
    """{(task, seed): [0/1, ...]} → an episodes frame (episode seeds seed + e)."""
    rows = [{"task": t, "method": method, "seed": s, "episode": e, "episode_seed": s + e, "success": bool(v),
             "success_any": bool(v), "first_success_step": 50 if v else -1}
            for (t, s), vals in outcomes.items() for e, v in enumerate(vals)]
    return pd.DataFrame(rows, columns=EPISODE_COLUMNS)


def test_two_level_bootstrap_of_a_synthetic_frame_has_the_known_answer():
    # task a: seed 100 always succeeds, seed 200 never (50 %); task b: always (100 %). Mean over tasks 75 %.
    df = frame({("a", 100): [1] * 4, ("a", 200): [0] * 4, ("b", 100): [1] * 4, ("b", 200): [1] * 4})
    est = success_interval(df, n_boot=4000)
    assert est.estimate == pytest.approx(75.0) and est.n_units == 16
    # resampling seeds: task a's rate is 0, 50 or 100 with probability 1/4, 1/2, 1/4 → the mean 50, 75, 100
    assert (est.lo, est.hi) == (50.0, 100.0)
    # episodes only (seeds fixed): within each seed every episode is alike → no spread at all
    eps = success_interval(df, n_boot=500, resample="episodes")
    assert eps.lo == eps.hi == 75.0
    # per task
    assert success_interval(df, task="b").lo == 100.0
    iv = method_intervals(df)["m"]
    assert iv["tasks"]["a"].estimate == 50.0 and iv["mean"].estimate == 75.0 and iv["seeds"] == [100, 200]
    assert iv["episodes_per_seed"] == 4


def test_two_level_bootstrap_covers_the_truth_and_episode_only_resampling_does_not():
    """Seed-to-seed variation of the policy is real variance: resampling seeds and episodes covers
    the true mean rate at about the nominal 95 %; resampling episodes alone under-covers."""
    rng = np.random.default_rng(0)
    hits = {"seeds_episodes": 0, "episodes": 0}
    reps, tasks, seeds, episodes, p = 120, 2, 5, 10, np.array([0.3, 0.6])
    for r in range(reps):
        values, strata, clusters = [], [], []
        for t in range(tasks):
            p_seed = rng.beta(5 * p[t], 5 * (1 - p[t]), seeds)  # each seed's policy has its own rate (mean p)
            for s in range(seeds):
                values += list(100.0 * (rng.random(episodes) < p_seed[s]))
                strata += [t] * episodes
                clusters += [s] * episodes
        truth = 100.0 * p.mean()
        for mode in hits:
            iv = hierarchical_bootstrap(values, strata, clusters, n_boot=400, seed=r, resample=mode)
            hits[mode] += iv.lo <= truth <= iv.hi
    cover = {k: v / reps for k, v in hits.items()}
    assert 0.85 <= cover["seeds_episodes"] <= 1.0, cover
    assert cover["episodes"] < cover["seeds_episodes"] - 0.1, cover


def test_paired_difference_uses_the_same_episodes_and_gives_a_verdict():
    rng = np.random.default_rng(1)
    base = {(t, s): rng.random(10) < 0.5 for t in ("a", "b") for s in (100, 200, 300)}  # shared episode difficulty
    a = frame({k: v | (np.arange(10) < 3) for k, v in base.items()}, "A")  # A also solves episodes 0-2
    b = frame(base, "B")
    df = pd.concat([a, b], ignore_index=True)
    d = paired_success_difference(df, "A", "B", n_boot=2000)
    truth = 100.0 * np.mean([((~v) & (np.arange(10) < 3)).mean() for v in base.values()])
    assert d.estimate == pytest.approx(truth)
    assert d.lo > 0  # A never does worse on any episode: paired, the gain is resolved
    pa = paired_episodes(df, "A", "B")
    assert len(pa) == 60 and (pa["A"] >= pa["B"]).all()
    # the observed resolvable difference is finite and positive; with no variation it is undefined
    assert resolvable_difference(df, "A", "B") > 0
    assert math.isnan(resolvable_difference(pd.concat([b, b.assign(method="C")]), "B", "C"))


def test_paired_difference_refuses_different_episodes():
    a = frame({("a", 100): [1, 0, 1]}, "A")
    b = frame({("a", 200): [1, 0, 1]}, "B")  # another training seed: other episode seeds
    with pytest.raises(ValueError, match="not evaluated on the same episodes"):
        paired_success_difference(pd.concat([a, b]), "A", "B")


def test_power_print_matches_a_hand_computed_binomial_case():
    # paper budget: 5 seeds x 20 episodes = 100 trials per task, five tasks at p = 0.5.
    # sd of the difference of two 5-task means = sqrt(2 · 5 · 0.25 / 100) / 5 = 0.0316228;
    # z(0.975) + z(0.8) = 1.959964 + 0.841621 = 2.801585 → δ = 0.088594 → 8.86 points.
    # a 10-point difference: n = 2 · 1.25 · 2.801585² / (25 · 0.01) = 78.49 → 79 trials = 16 episodes x 5 seeds
    p = budget_power("paper")
    assert p["trials"] == 100 and p["sd_points"] == pytest.approx(3.16228, abs=1e-4)
    assert p["delta_points"] == pytest.approx(8.8594, abs=1e-3)
    assert p["trials_for_target"] == 79 and p["episodes_for_target"] == 16
    line = power_line(p)
    assert "100 trials per task" in line and ">= 8.9 points" in line and "79 trials per task" in line
    # measured-looking rates: Σ p(1 − p) = 0 + 0.16 + 0.21 + 0.16 + 0.24 = 0.77 (vs 1.25 at p = 0.5)
    q = budget_power(episodes=5, seeds=3, rates=[0.0, 0.2, 0.3, 0.8, 0.4])
    assert q["delta_points"] == pytest.approx(100 * 2.801585 * math.sqrt(2 * 0.77 / 15) / 5, rel=1e-5)
    assert "p=0.00/0.20/0.30/0.80/0.40" in power_line(q)


def test_every_named_budget_states_what_it_resolves(capsys):
    from spa_lite.embodied.__main__ import main

    assert set(BUDGETS) == {"smoke", "default", "paper"}
    paper = get_budget("paper")
    assert len(paper.seeds) >= 5 and paper.episodes >= 20 and paper.demos == 25 and paper.horizon == 500
    deltas = [budget_power(n)["delta_points"] for n in ("smoke", "default", "paper")]
    assert deltas == sorted(deltas, reverse=True)  # bigger budgets resolve smaller differences
    assert main(["--power"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in out] == ["budget smoke", "budget default", "budget paper"]
    assert out[2] == power_line(budget_power("paper"))
    assert main(["--power", "--episodes", "20", "--seeds", "100,200,300,400,500"]) == 0
    assert ">= 8.9 points" in capsys.readouterr().out


def test_bad_input_names_the_parameter():
    df = frame({("a", 100): [1, 0]})
    with pytest.raises(ValueError, match="budget='huge'"):
        get_budget("huge")
    with pytest.raises(ValueError, match=r"seeds=\[100, 105\]"):
        Budget("x", demos=1, episodes=10, seeds=(100, 105), epochs=1, horizon=10)
    with pytest.raises(ValueError, match="rates="):
        budget_power("default", rates=[0.5, 0.5])
    with pytest.raises(ValueError, match="episodes"):
        budget_power(episodes=5)
    with pytest.raises(ValueError, match="resample='rows'"):
        success_interval(df, resample="rows")
    with pytest.raises(ValueError, match="value='reward'"):
        success_interval(df, value="reward")
    with pytest.raises(ValueError, match="method='x'"):
        success_interval(df, method="x")
    with pytest.raises(ValueError, match="lacks columns"):
        success_interval(df.drop(columns=["seed"]))
    with pytest.raises(ValueError, match="repeated"):
        success_interval(pd.concat([df, df]))
    with pytest.raises(ValueError, match="same method"):
        paired_success_difference(df, "m", "m")
    with pytest.raises(ValueError, match="strata has shape"):
        hierarchical_bootstrap([1.0, 2.0], [0], [0, 0])


def test_a_budget_survives_pickle_and_copy_equal_and_still_immutable():
    import copy
    import pickle

    from spa_lite.embodied.dmc_eval import DMC_BUDGETS

    for b in (BUDGETS["default"], DMC_BUDGETS["paper"]):
        for again in (pickle.loads(pickle.dumps(b)), copy.copy(b), copy.deepcopy(b)):
            assert again == b and again.config() == b.config() and again.purpose == b.purpose
    with pytest.raises(AttributeError, match="immutable"):
        BUDGETS["default"].demos = 3
    with pytest.raises(ValueError, match="views="):
        Budget("x", demos=1, episodes=1, seeds=(100,), views=())
    with pytest.raises(ValueError, match="colour"):
        Budget("x", demos=1, episodes=1, seeds=(100,), colour=3)
