"""Figures shared by the notebooks: radar charts, rank distributions, correlation plots.

Each function draws on a given ``ax`` (or a new figure), labels axes with units, adds a
legend, and returns the figure; :func:`save_figure` writes PNG (and PDF) atomically.

seaborn draws the correlation plot's fitted line and its bootstrap band (``regplot``: points
resampled, as the coefficient's interval). The bar and interval charts of the probe and the
embodied evaluation stay in matplotlib on purpose: their intervals are cluster bootstraps over
held-out scenes and two-level bootstraps over seeds and episodes (:mod:`spa_lite.stats`), which
seaborn's estimator intervals (i.i.d. resampling of the plotted rows) would silently replace by
narrower, wrong ones; those charts draw the intervals they are given.
"""
from spa_lite.plots.common import save_figure
from spa_lite.plots.correlation import correlation_plot
from spa_lite.plots.radar import radar_chart
from spa_lite.plots.ranks import rank_distribution_chart

__all__ = ["radar_chart", "rank_distribution_chart", "correlation_plot", "save_figure"]
