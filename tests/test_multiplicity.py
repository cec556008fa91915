"""Holm's correction, bootstrap p-values and the tolerance on interval bounds (issue 26, item 5)."""
import numpy as np
import pytest

from spa_lite.stats import (ZERO_TOL, Interval, add_holm, bootstrap_ci, bootstrap_p_value, holm_adjust,
                            paired_difference, verdict)


def test_holm_matches_a_hand_computed_case():
    # sorted: 0.005·4 = 0.02, 0.01·3 = 0.03, 0.03·2 = 0.06, 0.04·1 = 0.04 → running max 0.06
    adj = holm_adjust([0.01, 0.04, 0.03, 0.005])
    assert np.allclose(adj, [0.03, 0.06, 0.06, 0.02])
    # capped at 1, and one p is left as it is
    assert np.allclose(holm_adjust([0.5, 0.6]), [1.0, 1.0])
    assert np.allclose(holm_adjust([0.02]), [0.02])


def test_holm_is_never_below_the_raw_p_and_rejects_fewer_than_uncorrected():
    rng = np.random.default_rng(0)
    p = rng.uniform(0, 0.2, size=30)
    adj = holm_adjust(p)
    assert np.all(adj >= p - 1e-15)
    assert (adj < 0.05).sum() <= (p < 0.05).sum()
    # Holm is at least as strong as Bonferroni
    assert np.all(adj <= np.minimum(1, p * p.size) + 1e-15)


def test_holm_refuses_values_that_are_not_p_values():
    with pytest.raises(ValueError, match="p_values"):
        holm_adjust([0.1, 1.5])
    with pytest.raises(ValueError, match="p_values"):
        holm_adjust([np.nan])


def test_add_holm_skips_rows_without_a_p_value():
    rows = [{"p_value": 0.01}, {"p_value": None}, {"p_value": 0.04}]
    add_holm(rows)
    assert rows[0]["p_holm"] == pytest.approx(0.02) and rows[0]["resolved_holm"] is True
    assert rows[1]["p_holm"] is None and rows[1]["resolved_holm"] is None
    assert rows[2]["p_holm"] == pytest.approx(0.04) and rows[2]["resolved_holm"] is True
    assert all(r["holm_m"] == 2 for r in rows)


def test_bootstrap_p_value_agrees_with_the_interval():
    rng = np.random.default_rng(1)
    clear = paired_difference(rng.normal(1.0, 1.0, 200), rng.normal(0.0, 1.0, 200), n_boot=2000)
    assert clear.excludes(0.0) and clear.p_value < 0.05
    none = paired_difference(rng.normal(0.0, 1.0, 200), rng.normal(0.0, 1.0, 200), n_boot=2000)
    assert (none.p_value < 0.05) == none.excludes(0.0)
    assert bootstrap_p_value(np.array([1.0, 2.0, 3.0])) == 0.0
    assert bootstrap_p_value(np.array([-1.0, 1.0])) == 1.0


def test_a_bound_within_the_tolerance_of_zero_includes_it():
    iv = Interval(estimate=1e-3, lo=1.4e-15, hi=2e-3, level=0.95, n_units=10, n_boot=100)
    assert not iv.excludes(0.0)
    assert "no difference resolved" in verdict(iv, "a", "b")
    assert Interval(1e-3, 2 * ZERO_TOL, 2e-3, 0.95, 10, 100).excludes(0.0)
    # identical runs: a difference of floating-point noise resolves nothing
    a = np.linspace(0, 1, 50)
    d = paired_difference(a + 1e-14, a, n_boot=200)
    assert not d.excludes(0.0)
    assert bootstrap_ci(a, n_boot=200).p_value is not None
