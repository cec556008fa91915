"""Metrics on small hand-made long-format tables with known means, stds and ranks."""
import math

import numpy as np
import pandas as pd
import pytest

from spa_lite.paper import metrics as M


def _long(rows):
    return pd.DataFrame(rows, columns=["benchmark", "suite", "task", "method", "seed", "value"])


@pytest.fixture
def toy():
    """Methods A, B, C, D on tasks t1, t2 (seeds 1, 2). C is missing (OOM) on t1; A and B tie on t2."""
    v = {  # method: {task: (seed1, seed2)}
        "A": {"t1": (10, 20), "t2": (40, 40)},
        "B": {"t1": (20, 20), "t2": (30, 50)},
        "C": {"t1": (math.nan, math.nan), "t2": (0, 0)},
        "D": {"t1": (0, 0), "t2": (10, 10)},
    }
    rows = [("X", "S", t, m, s, val) for m, d in v.items() for t, vals in d.items()
            for s, val in zip((1, 2), vals)]
    return _long(rows)


def test_benchmark_means_seed_convention(toy):
    bm = M.benchmark_means(toy).set_index("method")
    # A: per seed (10+40)/2=25, (20+40)/2=30 → 27.5 ± sample std 3.5355
    assert bm.loc["A", "mean"] == pytest.approx(27.5)
    assert bm.loc["A", "std"] == pytest.approx(np.std([25, 30], ddof=1))
    assert bm.loc["B", "mean"] == pytest.approx(30.0)
    assert bm.loc["B", "std"] == pytest.approx(np.std([25, 35], ddof=1))
    assert bm.loc["A", "n_tasks"] == 2 and bm.loc["A", "n_seeds"] == 2
    # population std and the across-tasks convention differ
    bm0 = M.benchmark_means(toy, ddof=0).set_index("method")
    assert bm0.loc["A", "std"] == pytest.approx(2.5)
    bmt = M.benchmark_means(toy, std="tasks").set_index("method")
    assert bmt.loc["A", "std"] == pytest.approx(np.std([15, 40], ddof=1))
    bms = M.benchmark_means(toy, std="task_std").set_index("method")
    assert bms.loc["A", "std"] == pytest.approx((np.std([10, 20], ddof=1) + 0.0) / 2)
    bmp = M.benchmark_means(toy, std="pooled").set_index("method")
    assert bmp.loc["A", "std"] == pytest.approx(np.std([10, 20, 40, 40], ddof=1))
    assert bmp.loc["C", "mean"] == 0.0 and bmp.loc["C", "n_tasks"] == 2  # OOM t1 counted, not averaged


def test_benchmark_means_all_missing_block_is_flagged():
    df = _long([("X", "S", "t1", "A", 1, 50.0), ("X", "S", "t1", "B", 1, math.nan)])
    bm = M.benchmark_means(df).set_index("method")
    assert bm.loc["B", "status"] == "missing" and math.isnan(bm.loc["B", "mean"])
    assert bm.loc["A", "std"] == 0.0  # one run: no spread


def test_runs_convention_uses_seed_view_pairs():
    rows = []
    for seed, (left, right) in {1: (10, 30), 2: (20, 40)}.items():
        rows += [("F", "F", "t", "A", seed, left, "L"), ("F", "F", "t", "A", seed, right, "R")]
    df = pd.DataFrame(rows, columns=["benchmark", "suite", "task", "method", "seed", "value", "view"])
    runs = M.benchmark_means(df, std="runs").iloc[0]
    seeds = M.benchmark_means(df, std="seeds").iloc[0]
    assert runs["mean"] == pytest.approx(25) and seeds["mean"] == pytest.approx(25)
    assert runs["std"] == pytest.approx(np.std([10, 30, 20, 40], ddof=1))
    assert seeds["std"] == pytest.approx(np.std([20, 30], ddof=1))


def test_mean_rank_tie_rules(toy):
    # t1 means: A 15, B 20, C OOM, D 0; t2: A 40, B 40, C 0, D 10
    assert M.mean_rank(toy, tie="min").to_dict() == pytest.approx({"A": 1.5, "B": 1.0, "C": 3.5, "D": 3.0})
    # zero: C (0 %) ties D on t1 → both 3; t2: A,B 1 → average 1.5; C 4, D 3
    avg = M.mean_rank(toy, tie="average")
    assert avg["A"] == pytest.approx((2 + 1.5) / 2) and avg["C"] == pytest.approx((3.5 + 4) / 2)
    dense = M.mean_rank(toy, tie="dense")
    assert dense["A"] == pytest.approx((2 + 1) / 2) and dense["D"] == pytest.approx((3 + 2) / 2)
    mx = M.mean_rank(toy, tie="max")
    assert mx["B"] == pytest.approx((1 + 2) / 2)


def test_mean_rank_missing_rules(toy):
    worst = M.mean_rank(toy, missing="worst")
    assert worst["C"] == pytest.approx((4 + 4) / 2)  # after everyone on t1, last on t2
    assert worst["D"] == pytest.approx((3 + 3) / 2)
    drop = M.mean_rank(toy, missing="drop")
    assert drop["C"] == pytest.approx(4.0)  # only t2 counts
    ranks = M.task_ranks(toy, missing="drop")
    assert ranks.loc[ranks["task"] == "t1", "n_methods"].iloc[0] == 3


def test_top_k_share_and_rank_distribution(toy):
    top1 = M.top_k_share(toy, k=1)
    assert top1.to_dict() == pytest.approx({"A": 0.5, "B": 1.0, "C": 0.0, "D": 0.0})
    dist = M.rank_distribution(toy, max_rank=2)
    assert list(dist.columns) == ["1", "2", "≥3"]
    assert np.allclose(dist.sum(axis=1), 1.0)
    assert dist.loc["A"].tolist() == pytest.approx([0.5, 0.5, 0.0])
    assert dist.loc["D"].tolist() == pytest.approx([0.0, 0.0, 1.0])


def test_mean_success_rate_weightings():
    rows = [("X", "S1", "a", "A", 1, 10.0), ("X", "S1", "b", "A", 1, 30.0), ("X", "S1", "c", "A", 1, 50.0),
            ("Y", "S2", "d", "A", 1, 90.0), ("Y", "S3", "e", "A", 1, 70.0),
            ("X", "S1", "a", "B", 1, math.nan)]
    df = _long(rows)
    assert M.mean_success_rate(df)["A"] == pytest.approx(250 / 5)
    assert M.mean_success_rate(df, weighting="suites")["A"] == pytest.approx((30 + 90 + 70) / 3)
    assert M.mean_success_rate(df, weighting="benchmarks")["A"] == pytest.approx((30 + 80) / 2)
    assert M.mean_success_rate(df, missing="zero")["B"] == 0.0
    assert "B" not in M.mean_success_rate(df, missing="drop").index


def test_marks_and_percent_reduction():
    m = M.marks(pd.Series({"a": 60.0, "b": 60.0, "c": 58.7, "d": float("nan")}))
    assert m.to_dict() == {"a": "best", "b": "best", "c": "second", "d": "none"}
    low = M.marks(pd.Series({"a": 1.65, "b": 2.02, "c": 2.15}), higher_is_better=False)
    assert low.to_dict() == {"a": "best", "b": "second", "c": "none"}
    assert M.percent_reduction(1.65, 2.02) == pytest.approx(18.3, abs=0.05)
    with pytest.raises(ValueError, match="reference"):
        M.percent_reduction(1.0, 0.0)


def test_correlation_known_values():
    x = np.arange(10.0)
    s = M.correlation(x, 3 * x + 1)
    assert s["pearson_r"] == pytest.approx(1.0) and s["spearman_r"] == pytest.approx(1.0)
    assert s["n"] == 10 and s["pearson_p"] < 1e-6
    s = M.correlation(x, -(x ** 3))  # monotone but not linear
    assert s["spearman_r"] == pytest.approx(-1.0) and -1.0 < s["pearson_r"] < -0.9
    with pytest.raises(ValueError, match="at least 3"):
        M.correlation([1.0, 2.0], [1.0, 2.0])


def test_bad_parameters_raise_naming_them(toy):
    with pytest.raises(ValueError, match="tie='first'"):
        M.mean_rank(toy, tie="first")
    with pytest.raises(ValueError, match="missing='skip'"):
        M.task_ranks(toy, missing="skip")
    with pytest.raises(ValueError, match="std='sem'"):
        M.benchmark_means(toy, std="sem")
    with pytest.raises(ValueError, match="weighting"):
        M.mean_success_rate(toy, weighting="methods")
    with pytest.raises(ValueError, match="missing columns"):
        M.mean_rank(toy.drop(columns=["seed"]))
    with pytest.raises(ValueError, match="k=0"):
        M.top_k_share(toy, k=0)
