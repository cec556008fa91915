"""Uncertainty for everything the kit compares: bootstrap intervals, paired differences, power.

Conventions (written once, here):

- The unit of resampling is the thing that is *independent* in the experiment, never the row:
  held-out scenes for the pose probe (a scene gives V·(V−1) correlated pairs), episodes within
  (task, seed) for the embodied evaluation, samples for a pre-training report. ``groups`` names
  each row's unit; rows of one unit are resampled together (a cluster bootstrap).
- ``strata`` (optional) are resampled independently and the statistic is the *mean of the
  strata means* (e.g. the five-task mean of success rates: each task keeps its own episodes).
- Intervals are percentile intervals at ``level`` (95 % by default) from ``n_boot`` resamples
  drawn from ``numpy.random.default_rng(seed)`` — deterministic for a seed.
- "A is better than B" is claimed only from :func:`paired_difference`: both measured on the
  *same* units (same held-out pairs, same episode seeds), the interval of the mean difference
  excluding 0. :func:`verdict` turns that into words.
- A stratum with fewer than :data:`MIN_UNITS` independent units (one held-out scene) gives no interval:
  its bounds are NaN, its p-value 1, and it resolves nothing.
- Interval bounds are compared with a tolerance (:data:`ZERO_TOL`): a bound within 1e-9 of the value
  reads as including it, so floating-point noise in a difference of identical runs decides nothing.
- A table that makes many comparisons is corrected for multiplicity with Holm's step-down
  (:func:`holm_adjust`, :func:`add_holm`) on the bootstrap p-values (:func:`bootstrap_p_value`, the
  two-sided percentile-bootstrap p of "the mean is 0", the one whose 95 % interval is the reported one).
- :func:`binomial_power` answers "how many episodes per task resolve a difference δ in a
  T-task mean success rate" with the normal approximation of two independent binomials
  (or, paired, of their difference), which is what the embodied budgets print.

scipy is used for the normal quantiles; the resampling is a few lines of numpy, because
``scipy.stats.bootstrap`` has no cluster or stratified resampling. Holm's correction is six lines here
because scipy has only Benjamini–Hochberg (``scipy.stats.false_discovery_control``), and statsmodels'
``multipletests`` would be a heavy dependency for it.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np

from spa_lite.utils.validate import check_range

ZERO_TOL = 1e-9  # an interval bound this close to the tested value counts as touching it
MIN_UNITS = 2  # a stratum with fewer independent units has no spread to resample: the interval has no bounds


@dataclass
class Interval:
    """A point estimate with its bootstrap interval."""

    estimate: float  # the statistic on the data as observed
    lo: float  # lower end of the percentile interval
    hi: float  # upper end
    level: float  # coverage the interval aims at (0.95)
    n_units: int  # independent units resampled (scenes, episodes, ...)
    n_boot: int  # bootstrap resamples
    p_value: float | None = None  # two-sided bootstrap p of "the mean is 0" (bootstrap_p_value); None: not computed

    def as_dict(self) -> dict:
        return asdict(self)

    def excludes(self, value: float = 0.0, tol: float = ZERO_TOL) -> bool:
        """True when ``value`` lies outside [lo − tol, hi + tol]: a bound within ``tol`` of it includes it.
        An interval with no bounds (NaN: fewer than :data:`MIN_UNITS` units somewhere) excludes nothing."""
        if not (math.isfinite(self.lo) and math.isfinite(self.hi)):
            return False
        return not (self.lo - tol <= value <= self.hi + tol)

    def __str__(self) -> str:
        if not (math.isfinite(self.lo) and math.isfinite(self.hi)):
            return f"{self.estimate:.4g} [no interval: fewer than {MIN_UNITS} units in a stratum]"
        return f"{self.estimate:.4g} [{self.lo:.4g}, {self.hi:.4g}]"


def _codes(labels: Sequence | np.ndarray | None, n: int, name: str, default_each: bool = True) -> np.ndarray:
    """Integer codes 0..k-1 of ``labels``; None → each row its own label (or all one label)."""
    if labels is None:
        return np.arange(n) if default_each else np.zeros(n, dtype=np.int64)
    arr = np.asarray(labels)
    if arr.shape != (n,):
        raise ValueError(f"{name} has shape {arr.shape}; it must give one label per value ({n},)")
    return np.unique(arr, return_inverse=True)[1].reshape(n)


def _check(values, n_boot: int, level: float) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 1 or v.size == 0:
        raise ValueError(f"values must be a non-empty 1-D array, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("values hold NaN or inf; drop or impute them before bootstrapping")
    check_range("n_boot", n_boot, 1, integer=True)
    check_range("level", level, 0.0, 1.0, lo_inclusive=False, hi_inclusive=False)
    return v


def _resampled_means(v: np.ndarray, groups: np.ndarray, strata: np.ndarray, n_boot: int,
                     rng: np.random.Generator) -> tuple[float, np.ndarray, int, int]:
    """Observed statistic, its bootstrap replicates [n_boot], the number of units and the fewest units of a stratum."""
    est, reps, units, fewest = 0.0, np.zeros(n_boot), 0, None
    n_strata = int(strata.max()) + 1
    for s in range(n_strata):
        rows = strata == s
        g = np.unique(groups[rows], return_inverse=True)[1]
        k = int(g.max()) + 1
        sums = np.bincount(g, weights=v[rows], minlength=k)
        counts = np.bincount(g, minlength=k).astype(np.float64)
        est += sums.sum() / counts.sum()
        draw = rng.multinomial(k, np.full(k, 1.0 / k), size=n_boot).astype(np.float64)  # [n_boot, k]
        reps += (draw @ sums) / (draw @ counts)
        units += k
        fewest = k if fewest is None else min(fewest, k)
    return est / n_strata, reps / n_strata, units, fewest


def bootstrap_ci(values, groups=None, strata=None, n_boot: int = 2000, level: float = 0.95,
                 seed: int = 0) -> Interval:
    """Mean of ``values`` (or the mean of strata means) with a cluster-bootstrap interval.

    ``groups``: the independent unit of each value (resampled together; default: each value);
    ``strata``: resampled separately, the statistic averaging the strata means.
    """
    v = _check(values, n_boot, level)
    g, s = _codes(groups, v.size, "groups"), _codes(strata, v.size, "strata", default_each=False)  # groups re-coded per stratum
    rng = np.random.default_rng(seed)
    est, reps, units, fewest = _resampled_means(v, g, s, n_boot, rng)
    if fewest < MIN_UNITS:
        # One unit (one held-out scene, one episode) gives every resample the same mean: a zero-width
        # "interval" that would resolve any difference. There is no interval; nothing is resolved.
        return Interval(float(est), float("nan"), float("nan"), level, units, n_boot, 1.0)
    a = (1.0 - level) / 2.0
    lo, hi = np.quantile(reps, [a, 1.0 - a])
    return Interval(float(est), float(lo), float(hi), level, units, n_boot, bootstrap_p_value(reps))


def bootstrap_p_value(replicates, value: float = 0.0, tol: float = ZERO_TOL) -> float:
    """Two-sided percentile-bootstrap p-value of "the statistic is ``value``": twice the smaller share of
    replicates on either side of it (replicates within ``tol`` count on both sides), at most 1.

    The smallest level whose percentile interval just touches ``value``: p < 1 − level exactly when the
    interval at ``level`` excludes it (up to the quantiles' interpolation). With B replicates it is never
    below 2 / (B + 1)'s neighbourhood: report it as "< 1/B" when it is 0.
    """
    r = np.asarray(replicates, dtype=np.float64)
    if r.ndim != 1 or r.size == 0:
        raise ValueError(f"replicates must be a non-empty 1-D array, got shape {r.shape}")
    below = float(np.mean(r <= value + tol))
    above = float(np.mean(r >= value - tol))
    return float(min(1.0, 2.0 * min(below, above)))


def p_text(p, fmt=lambda x: f"{x:.3g}") -> str:
    """A bootstrap p-value in words: ``-`` when absent, ``< 1/B`` when 0 (no resample crossed the tested value,
    :func:`bootstrap_p_value`), else ``fmt(p)``."""
    if p is None or not np.isfinite(float(p)):
        return "-"
    return "< 1/B" if p == 0 else fmt(float(p))


def holm_adjust(p_values) -> np.ndarray:
    """Holm's (1979) step-down adjusted p-values, in the input order: sort ascending, multiply the
    k-th smallest (0-based) by m − k, take the running maximum, cap at 1. Rejecting where the adjusted
    p < α controls the family-wise error rate at α over the m comparisons."""
    p = np.asarray(p_values, dtype=np.float64)
    if p.ndim != 1 or np.any(~np.isfinite(p)) or np.any((p < 0) | (p > 1)):
        raise ValueError(f"p_values={list(np.atleast_1d(p))!r} must be a 1-D list of numbers in [0, 1]")
    m = p.size
    order = np.argsort(p, kind="stable")
    adj = np.minimum(1.0, np.maximum.accumulate((m - np.arange(m)) * p[order]))
    out = np.empty(m)
    out[order] = adj
    return out


def add_holm(rows: list[dict], alpha: float = 0.05, p_key: str = "p_value") -> list[dict]:
    """Rows of one comparison table, each with a p-value under ``p_key`` (None: the row takes no part),
    gain ``p_holm`` (the Holm-adjusted p over the rows that have one), ``resolved_holm`` (p_holm < α) and
    ``holm_m`` (the number of comparisons corrected over). Returns the same list."""
    check_range("alpha", alpha, 0.0, 1.0, lo_inclusive=False, hi_inclusive=False)
    idx = [i for i, r in enumerate(rows) if r.get(p_key) is not None and np.isfinite(r[p_key])]
    adj = holm_adjust([rows[i][p_key] for i in idx]) if idx else []
    for r in rows:
        r.update(p_holm=None, resolved_holm=None, holm_m=len(idx))
    for i, a in zip(idx, adj):
        rows[i].update(p_holm=float(a), resolved_holm=bool(a < alpha))
    return rows


def paired_difference(a, b, groups=None, strata=None, n_boot: int = 2000, level: float = 0.95,
                      seed: int = 0) -> Interval:
    """Mean of ``a − b`` over the same units with a paired (cluster) bootstrap interval.

    ``a`` and ``b`` must be aligned: row i of both is the same held-out pair / episode.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired values must have the same shape (same units), got {a.shape} and {b.shape}")
    return bootstrap_ci(a - b, groups, strata, n_boot, level, seed)


def verdict(diff: Interval, name_a: str, name_b: str, lower_is_better: bool = True) -> str:
    """Words for a paired difference ``a − b``: who is better, or "no difference resolved"."""
    if not diff.excludes(0.0):
        return f"{name_a} vs {name_b}: no difference resolved ({diff})"
    a_better = (diff.hi < 0) == lower_is_better
    winner, loser = (name_a, name_b) if a_better else (name_b, name_a)
    return f"{winner} better than {loser} (difference {name_a} − {name_b} = {diff})"


def z_quantile(p: float) -> float:
    """Standard normal quantile (scipy)."""
    from scipy.stats import norm

    return float(norm.ppf(p))


def binomial_power(rates: Sequence[float], episodes: int | None = None, delta: float | None = None,
                   alpha: float = 0.05, power: float = 0.8, paired: bool = False) -> dict:
    """Power of comparing the T-task mean success rate of two encoders (normal approximation).

    ``rates`` [T]: the success rates (0–1) assumed per task. Per encoder, the variance of the
    T-task mean with ``n`` episodes per task is Σ p(1−p) / (n T²); the difference of two
    independent encoders has twice that. ``paired=True`` (same episode seeds) is bounded by the
    same number here: without the per-episode correlation, which is unknown before the runs,
    pairing is assumed to gain nothing (conservative). Give ``episodes`` to get the smallest
    difference resolvable at (``alpha`` two-sided, ``power``), or ``delta`` to get the episodes
    per task needed. Returns both keys filled in, plus the z values.
    """
    p = np.asarray(rates, dtype=np.float64)
    if p.ndim != 1 or p.size == 0 or np.any((p < 0) | (p > 1)):
        raise ValueError(f"rates={list(rates)!r} must be a non-empty list of success rates in [0, 1]")
    check_range("alpha", alpha, 0.0, 1.0, lo_inclusive=False, hi_inclusive=False)
    check_range("power", power, 0.0, 1.0, lo_inclusive=False, hi_inclusive=False)
    if (episodes is None) == (delta is None):
        raise ValueError(f"give exactly one of episodes={episodes!r} and delta={delta!r}")
    t = p.size
    var_sum = float((p * (1 - p)).sum())
    z = z_quantile(1 - alpha / 2) + z_quantile(power)
    out = {"tasks": t, "rates": p.tolist(), "alpha": alpha, "power": power, "paired": paired, "z_total": z}
    if episodes is not None:
        check_range("episodes", episodes, 1, integer=True)
        sd = math.sqrt(2.0 * var_sum / episodes) / t
        out.update(episodes=episodes, sd_difference=sd, delta=z * sd)
    else:
        check_range("delta", delta, 0.0, 1.0, lo_inclusive=False)
        n = 2.0 * var_sum * z * z / (t * t * delta * delta)
        out.update(delta=delta, episodes=int(math.ceil(n)), sd_difference=math.sqrt(2.0 * var_sum / max(n, 1e-12)) / t)
    return out


__all__ = ["Interval", "ZERO_TOL", "p_text", "MIN_UNITS", "bootstrap_ci", "paired_difference", "verdict", "binomial_power", "z_quantile",
           "bootstrap_p_value", "holm_adjust", "add_holm"]
