"""Meta-World, VC-1's protocol: 5 tasks, scripted experts, success %.

:mod:`spa_lite.embodied.runner`, :mod:`spa_lite.embodied.compare`.

Its engine is its own around the shared train-then-roll-out step: the VC-1 MLP on the fused [CLS] history and
``obs[:4]``, the scripted experts' demos (:mod:`spa_lite.embodied.demos`), success at the final step (or any
step), the camera and the state-noise controls in each record's identity, so the committed records
(``data/fig6/embodied``, ``data/reported``) keep their hashes. Budgets: :mod:`spa_lite.embodied.budgets`.
"""
from __future__ import annotations

from spa_lite.embodied.suites.base import Engine

SMOKE_TASK = "button-press-topdown"  # the smoke budget's task: one whose expert succeeds within its 100 steps


def _config():
    from spa_lite.embodied.runner import EmbodiedConfig

    return EmbodiedConfig


def _compare(encoders, out, budget, ceiling, demo_root, progress, **sizes):
    from spa_lite.embodied.compare import run_comparison

    if budget == "smoke":  # as `spa-lite embodied`: the smoke budget's task is one whose expert is quick
        sizes.setdefault("tasks", SMOKE_TASK)
    return run_comparison(encoders, out, budget, ceiling=ceiling, demo_root=demo_root, progress=progress, **sizes)


def engine() -> Engine:
    return Engine("metaworld", _config, _compare, "spa_lite.embodied.runner")
