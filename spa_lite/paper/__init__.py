"""The SPA paper's own numbers: tables as data, aggregates, and the reproducibility report.

``extract`` (LaTeX → ``data/paper/*.csv``), ``tables`` (loaders), ``metrics`` (means ± std,
Mean S.R., ranks, correlation — also for our own long-format results), ``derive`` (the
paper's tables recomputed in their printed shape), ``checks`` (every printed number with its
candidate recomputations and the printed cells each reads), ``consistency`` (the statuses).
"""
