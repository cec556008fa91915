"""Figures shared by the notebooks: radar charts, rank distributions, correlation plots.

Each function draws on a given ``ax`` (or a new figure), labels axes with units, adds a
legend, and returns the figure; :func:`save_figure` writes PNG (and PDF) atomically.
"""
from spa_lite.plots.common import save_figure
from spa_lite.plots.correlation import correlation_plot
from spa_lite.plots.radar import radar_chart
from spa_lite.plots.ranks import rank_distribution_chart

__all__ = ["radar_chart", "rank_distribution_chart", "correlation_plot", "save_figure"]
