"""Shared plots: they draw what they are given, label it, and refuse bad input."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from spa_lite.plots import correlation_plot, radar_chart, rank_distribution_chart, save_figure  # noqa: E402


def test_correlation_plot_fits_line_and_reports_stats():
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    y = 2.0 * x + 1.0
    fig, s = correlation_plot(x, y, list("abcde"), "error (m)", "success (%)", title="t")
    assert s["slope"] == pytest.approx(2.0) and s["intercept"] == pytest.approx(1.0)
    assert s["pearson_r"] == pytest.approx(1.0) and s["n"] == 5
    ax = fig.axes[0]
    assert ax.get_xlabel() == "error (m)" and ax.get_ylabel() == "success (%)"
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("Pearson" in t and "Spearman" in t and "p=" in t for t in legend)
    assert sorted(t.get_text() for t in ax.texts) == list("abcde")
    plt.close(fig)
    with pytest.raises(ValueError, match="labels has 2"):
        correlation_plot(x, y, ["a", "b"], "x", "y")


def test_correlation_plot_line_passes_through_the_fit_and_band_only_with_bootstrap():
    from matplotlib.collections import PolyCollection

    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    y = np.array([3.0, 4.0, 8.0, 9.0, 10.0, 14.0])
    fig, s = correlation_plot(x, y, list("abcdef"), "x", "y")
    line = fig.axes[0].get_lines()[0]
    xs, ys = np.asarray(line.get_xdata()), np.asarray(line.get_ydata())
    assert xs.min() == pytest.approx(1.0) and xs.max() == pytest.approx(6.0)  # truncated to the data
    assert ys == pytest.approx(s["slope"] * xs + s["intercept"])  # the drawn line is the reported fit
    assert not [c for c in fig.axes[0].collections if isinstance(c, PolyCollection)]  # no band without n_boot
    plt.close(fig)
    fig, s = correlation_plot(x, y, list("abcdef"), "x", "y", n_boot=200)
    bands = [c for c in fig.axes[0].collections if isinstance(c, PolyCollection)]
    assert len(bands) == 1  # the line's bootstrap band
    lo, hi = bands[0].get_paths()[0].vertices[:, 1].min(), bands[0].get_paths()[0].vertices[:, 1].max()
    assert lo < s["intercept"] + s["slope"] * 1.0 and hi > s["intercept"] + s["slope"] * 6.0
    plt.close(fig)


def test_radar_chart_one_line_per_method_and_normalisation():
    v = pd.DataFrame({"A": [50.0, 20.0, 80.0], "B": [25.0, 40.0, np.nan]}, index=["p", "q", "r"])
    fig = radar_chart(v, normalize="max", title="radar")
    ax = fig.axes[0]
    lines = ax.get_lines()
    assert [l.get_label() for l in lines] == ["A", "B"]
    r_a = lines[0].get_ydata()
    assert r_a[:3].tolist() == pytest.approx([1.0, 0.5, 1.0]) and r_a[-1] == r_a[0]  # closed polygon
    assert "n/a: B" in ax.get_xticklabels()[2].get_text()  # the missing value is flagged
    plt.close(fig)
    with pytest.raises(ValueError, match="normalize='log'"):
        radar_chart(v, normalize="log")
    with pytest.raises(ValueError, match="at least 3"):
        radar_chart(v.iloc[:2])
    with pytest.raises(ValueError, match=r"methods=\['Z'\]"):
        radar_chart(v, methods=["Z"])


def test_rank_distribution_chart_pie_and_bar(tmp_path):
    dist = pd.DataFrame({"1": [0.5, 0.2], "2": [0.25, 0.3], "3": [0.25, 0.1], "≥4": [0.0, 0.4]},
                        index=["A", "B"])
    fig = rank_distribution_chart(dist, kind="pie")
    assert [a.get_title() for a in fig.axes[:2]] == ["A", "B"]
    assert len(fig.legends[0].get_texts()) == 4
    paths = save_figure(fig, tmp_path / "ranks")
    assert [p.suffix for p in paths] == [".png", ".pdf"] and all(p.stat().st_size > 0 for p in paths)
    plt.close(fig)
    fig, ax = plt.subplots()
    rank_distribution_chart(dist, kind="bar", ax=ax)
    widths = [p.get_width() for p in ax.patches]
    assert sum(widths) == pytest.approx(200.0)  # two rows of 100 %
    assert ax.get_xlabel() == "share of tasks (%)"
    plt.close(fig)
    with pytest.raises(ValueError, match="sum to 1"):
        rank_distribution_chart(dist * 2)
    with pytest.raises(ValueError, match="kind='donut'"):
        rank_distribution_chart(dist, kind="donut")
