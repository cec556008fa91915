"""Franka Kitchen, R3M's protocol: 5 tasks x 2 views, success %.

:mod:`spa_lite.embodied.kitchen_eval`: BC steps (not epochs), the joint positions as proprioception, a blind
control and the state ceiling beside every encoder."""
from __future__ import annotations

from spa_lite.embodied.suites.base import Engine


def _config():
    from spa_lite.embodied.kitchen_eval import KitchenEvalConfig

    return KitchenEvalConfig


def _compare(encoders, out, budget, ceiling, demo_root, progress, **sizes):
    from spa_lite.embodied.kitchen_eval import run_kitchen_comparison

    return run_kitchen_comparison(encoders, out, budget, ceiling=ceiling, demo_root=demo_root, progress=progress,
                                  **sizes)


def engine() -> Engine:
    return Engine("kitchen", _config, _compare, "spa_lite.embodied.kitchen_eval")
