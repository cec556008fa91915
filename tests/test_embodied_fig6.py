"""Our Fig. 6: success against pose error with both intervals, and the bootstrap of a correlation."""
import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from spa_lite.embodied.plots import (fig6_points, find_probe_results, pose_vs_success,  # noqa: E402
                                     pose_vs_success_figure)
from spa_lite.embodied.results import result_row  # noqa: E402
from spa_lite.embodied.runner import method_name  # noqa: E402
from spa_lite.embodied.stats import EPISODE_COLUMNS  # noqa: E402
from spa_lite.plots.correlation import correlation_interval, correlation_plot  # noqa: E402


def test_correlation_interval_on_points_with_a_known_correlation():
    rng = np.random.default_rng(0)
    cov = [[1.0, 0.6], [0.6, 1.0]]
    x, y = rng.multivariate_normal([0, 0], cov, 400).T
    iv = correlation_interval(x, y, "pearson", n_boot=1000)
    assert iv.lo < 0.6 < iv.hi and iv.lo > 0.45 and iv.hi < 0.75  # covers the truth, excludes 0
    assert iv.estimate == pytest.approx(np.corrcoef(x, y)[0, 1])
    # a monotone but non-linear relation: Spearman is exactly 1 in every resample
    s = correlation_interval(np.arange(12.0), np.exp(np.arange(12.0)), "spearman", n_boot=300)
    assert s.estimate == pytest.approx(1.0) and s.lo == pytest.approx(1.0) and s.hi == pytest.approx(1.0)
    # 12 points with zero Pearson correlation (y = x² on a symmetric x): the interval holds 0
    u = np.arange(12.0) - 5.5
    z = correlation_interval(u, u ** 2, n_boot=1000, seed=3)
    assert z.estimate == pytest.approx(0.0, abs=1e-12) and z.lo < 0 < z.hi
    assert correlation_interval(x, y, n_boot=200, seed=5) == correlation_interval(x, y, n_boot=200, seed=5)


def test_correlation_interval_coverage_is_near_nominal():
    rng = np.random.default_rng(1)
    hits = 0
    for r in range(150):
        x, y = rng.multivariate_normal([0, 0], [[1, 0.5], [0.5, 1]], 40).T
        iv = correlation_interval(x, y, n_boot=400, seed=r)
        hits += iv.lo <= 0.5 <= iv.hi
    assert 0.85 <= hits / 150 <= 0.99


def _probe(folder, spec, err, std=0.01, interval=True, pooling="cls"):
    folder.mkdir(parents=True)
    r = {"encoder": spec, "params": {"pooling": pooling},
         "translation_error": {"per_seed": [err], "mean": err, "std": std},
         "rotation_error_deg": {"per_seed": [100 * err], "mean": 100 * err, "std": 100 * std}}
    if interval:
        r["interval"] = {m: {"estimate": v, "lo": v - 0.02 * k, "hi": v + 0.03 * k, "level": 0.95, "n_units": 100,
                             "n_boot": 2000} for m, v, k in (("translation_error", err, 1), ("rotation_error_deg",
                                                                                             100 * err, 100))}
    (folder / "result.json").write_text(json.dumps(r))


def _episodes(method, rate, rng, seeds=(100, 200, 300), episodes=10):
    rows = [{"task": t, "method": method, "seed": s, "episode": e, "episode_seed": s + e,
             "success": bool(rng.random() < rate), "success_any": True, "first_success_step": 10}
            for t in ("reach", "drawer-open") for s in seeds for e in range(episodes)]
    return pd.DataFrame(rows, columns=EPISODE_COLUMNS)


def test_fig6_with_twelve_encoders_has_both_intervals_and_correlation_intervals(tmp_path):
    rng = np.random.default_rng(2)
    specs = [f"runs/enc{i:02d}" for i in range(11)] + ["control:pixels8"]
    errs = np.linspace(0.2, 0.8, len(specs))
    eps = []
    for i, (spec, err) in enumerate(zip(specs, errs)):
        _probe(tmp_path / "probe" / f"e{i}", spec, err, interval=i % 2 == 0)  # half with intervals, half without
        eps.append(_episodes(method_name(spec), 0.9 - err, rng))
    _probe(tmp_path / "probe" / "e0__mean", specs[0], 0.99, pooling="mean")  # another pooling: not matched
    ep = pd.concat(eps, ignore_index=True)
    found = find_probe_results([tmp_path / "probe"])
    assert len(found) == 12 and "control-pixels8" in found and found["enc00"].parent.name == "e0"
    pts = fig6_points(ep, [tmp_path / "probe"], n_boot=300)
    assert len(pts) == 12
    with_iv = pts.set_index("method").loc["enc00"]
    assert with_iv["x_lo"] == pytest.approx(errs[0] - 0.02) and with_iv["x_hi"] == pytest.approx(errs[0] + 0.03)
    assert "held-out scenes" in with_iv["x_source"]
    without = pts.set_index("method").loc["enc01"]  # mean ± std fallback
    assert without["x_lo"] == pytest.approx(errs[1] - 0.01) and "std" in without["x_source"]
    assert (pts["y_lo"] <= pts["y"]).all() and (pts["y"] <= pts["y_hi"]).all() and (pts["y_hi"] > pts["y_lo"]).any()
    fig, stats, _ = pose_vs_success(ep, [tmp_path / "probe"], n_boot=300)
    assert stats["n"] == 12 and stats["pearson_r"] < -0.8 and stats["spearman_p"] < 0.01
    assert stats["pearson_ci"]["hi"] < 0 and stats["spearman_ci"]["lo"] <= stats["spearman_r"]
    ax = fig.axes[0]
    bars = [c for c in ax.containers if isinstance(c, matplotlib.container.ErrorbarContainer)]
    assert bars and bars[0].has_xerr and bars[0].has_yerr
    assert "CI" in ax.get_legend().get_texts()[-1].get_text()
    assert ax.get_xlabel().startswith("pose-probe translation error")
    plt.close(fig)
    fig, both, allpts = pose_vs_success_figure(ep, [tmp_path / "probe"], n_boot=200)
    assert set(both) == {"translation_error", "rotation_error_deg"} and len(allpts) == 24
    plt.close(fig)


def test_fig6_from_the_long_results_frame_and_bad_input(tmp_path):
    specs = {"random:tiny": (0.30, 2), "runs/mae_tiny": (0.20, 5), "runs/spa_tiny": (0.10, 8)}
    for spec, (err, _) in specs.items():
        _probe(tmp_path / "probe" / method_name(spec), spec, err, interval=False)
    df = pd.DataFrame([result_row("reach", method_name(s), seed, k, 10) for s, (_, k) in specs.items()
                       for seed in (100, 200)])
    fig, stats, pts = pose_vs_success(df, [tmp_path / "probe"], n_boot=100)
    assert stats["pearson_r"] == pytest.approx(-1.0) and set(pts["y_source"]) == {"mean ± std over seeds"}
    plt.close(fig)
    with pytest.raises(ValueError, match="at least 3"):
        pose_vs_success(df[df["method"] != "spa_tiny"], [tmp_path / "probe"])
    with pytest.raises(ValueError, match="metric='psnr'"):
        fig6_points(df, [tmp_path / "probe"], metric="psnr")
    with pytest.raises(ValueError, match="does not exist"):
        find_probe_results([tmp_path / "nope"])
    _probe(tmp_path / "probe2" / "again", "runs/spa_tiny", 0.5, interval=False)
    with pytest.raises(ValueError, match="two results for 'spa_tiny'"):
        find_probe_results([tmp_path / "probe", tmp_path / "probe2"])
    with pytest.raises(ValueError, match="method='kendall'"):
        correlation_interval([1, 2, 3], [1, 2, 3], method="kendall")
    with pytest.raises(ValueError, match="at least 3"):
        correlation_interval([1, 2], [1, 2])
    with pytest.raises(ValueError, match=r"xerr has shape \(2,\)"):
        correlation_plot([1, 2, 3], [1, 2, 4], list("abc"), "x", "y", xerr=[0.1, 0.2])


def test_a_constant_success_rate_gives_no_correlation_interval_instead_of_an_error():
    """At the smoke budget every encoder may score 0 %: the plot is drawn, the CIs are None with the reason."""
    import matplotlib.pyplot as plt
    import numpy as np

    from spa_lite.plots.correlation import correlation_plot

    fig, stats = correlation_plot(np.array([0.5, 0.6, 0.7, 0.8]), np.zeros(4), ["a", "b", "c", "d"], "pose error",
                                  "success (%)", n_boot=200)
    assert stats["pearson_ci"] is None and stats["spearman_ci"] is None
    plt.close(fig)
