"""Bootstrap intervals and the power calculation (spa_lite.stats)."""
import math

import numpy as np
import pytest

from spa_lite.stats import binomial_power, bootstrap_ci, paired_difference, verdict


def test_bootstrap_covers_the_true_mean_at_about_its_nominal_rate():
    # 200 synthetic experiments: clustered data (random cluster effect + noise), true mean 1.0
    rng = np.random.default_rng(0)
    hits = 0
    for rep in range(200):
        k, per = 30, 6
        effect = rng.normal(0, 1.0, k)
        values = 1.0 + np.repeat(effect, per) + rng.normal(0, 0.5, k * per)
        ci = bootstrap_ci(values, groups=np.repeat(np.arange(k), per), n_boot=400, seed=rep)
        hits += ci.lo <= 1.0 <= ci.hi
    assert 0.88 <= hits / 200 <= 0.99


def test_row_bootstrap_of_clustered_data_is_too_narrow():
    # why groups matter: ignoring the clusters under-covers badly
    rng = np.random.default_rng(1)
    k, per = 20, 10
    effect = rng.normal(0, 1.0, k)
    values = np.repeat(effect, per) + rng.normal(0, 0.1, k * per)
    rows = bootstrap_ci(values, n_boot=500)
    clusters = bootstrap_ci(values, groups=np.repeat(np.arange(k), per), n_boot=500)
    assert (clusters.hi - clusters.lo) > 2.0 * (rows.hi - rows.lo)


def test_stratified_mean_is_the_mean_of_strata_means_and_deterministic():
    values = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    strata = np.array([0, 0, 0, 1, 1, 1, 1, 1, 1, 1])
    ci = bootstrap_ci(values, strata=strata, n_boot=300, seed=3)
    assert ci.estimate == pytest.approx(0.5)  # (1 + 0) / 2, not 3/10
    assert ci.lo == ci.hi == pytest.approx(0.5)  # each stratum is constant
    assert bootstrap_ci(values, strata=strata, n_boot=300, seed=3) == ci


def test_paired_difference_resolves_what_unpaired_spread_hides():
    rng = np.random.default_rng(2)
    base = rng.normal(0, 5.0, 300)  # large per-unit difficulty, shared by both methods
    a, b = base + 0.3 + rng.normal(0, 0.1, 300), base + rng.normal(0, 0.1, 300)
    d = paired_difference(a, b, n_boot=1000)
    assert d.estimate == pytest.approx(0.3, abs=0.05) and d.lo > 0
    assert "b better than a" in verdict(d, "a", "b", lower_is_better=True)
    same = paired_difference(b, b + rng.normal(0, 0.1, 300), n_boot=1000)
    assert "no difference resolved" in verdict(same, "x", "y")


def test_bad_input_names_the_parameter():
    with pytest.raises(ValueError, match="groups"):
        bootstrap_ci([1.0, 2.0], groups=[0])
    with pytest.raises(ValueError, match="NaN"):
        bootstrap_ci([1.0, float("nan")])
    with pytest.raises(ValueError, match="same shape"):
        paired_difference([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="rates"):
        binomial_power([1.5], episodes=10)
    with pytest.raises(ValueError, match="exactly one"):
        binomial_power([0.5], episodes=10, delta=0.1)


def test_power_matches_a_hand_computed_binomial_case():
    # five tasks at p = 0.5: var of the 5-task mean per encoder = 5·0.25 / (n·25); difference ×2.
    # z(0.975) + z(0.8) = 1.95996 + 0.84162 = 2.80158; δ = 0.1 → n = 2·1.25·2.80158² / (25·0.01) = 78.49
    out = binomial_power([0.5] * 5, delta=0.10)
    assert out["z_total"] == pytest.approx(2.80158, abs=1e-4)
    assert out["episodes"] == 79
    res = binomial_power([0.5] * 5, episodes=15)  # the kit's old 5 episodes × 3 seeds
    assert res["sd_difference"] == pytest.approx(math.sqrt(2 * 1.25 / 15) / 5)
    assert res["delta"] == pytest.approx(2.80158 * math.sqrt(2 * 1.25 / 15) / 5, rel=1e-4)  # ≈ 0.229


def test_one_unit_gives_no_interval_and_resolves_nothing():
    """Eight pairs of one held-out scene are one unit: every resample has the same mean, so the
    percentile "interval" would have zero width and resolve any difference. It has no bounds instead."""
    from spa_lite.stats import MIN_UNITS, bootstrap_ci, paired_difference, verdict

    a, b = np.full(8, 1.0), np.full(8, 0.2)
    d = paired_difference(a, b, groups=np.zeros(8), n_boot=200)
    assert MIN_UNITS == 2 and d.n_units == 1 and d.estimate == pytest.approx(0.8)
    assert np.isnan(d.lo) and np.isnan(d.hi) and d.p_value == 1.0 and not d.excludes(0.0)
    assert "no difference resolved" in verdict(d, "a", "b")
    # two units suffice for an interval; a 5-task mean with one episode in one task has none
    assert bootstrap_ci([0.0, 1.0], groups=[0, 1], n_boot=200).excludes(5.0)
    strata = np.repeat(np.arange(5), [4, 4, 4, 4, 1])
    assert np.isnan(bootstrap_ci(np.arange(17.0), strata=strata, n_boot=200).lo)


def test_p_text_says_below_resolution_for_a_zero_bootstrap_p():
    from spa_lite.stats import p_text

    assert p_text(0.0) == "< 1/B" and p_text(0.01234) == "0.0123" and p_text(None) == "-"
    assert p_text(float("nan")) == "-" and p_text(0.5, lambda x: f"{x:.3f}") == "0.500"
