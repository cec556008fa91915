"""Meta-World with a diffusion policy, DP3's setup (the paper's "Meta-World" benchmark), success %.

:mod:`spa_lite.embodied.diffusion`: the frozen [CLS] into a DDPM policy, receding-horizon DDIM sampling, success at
any step."""
from __future__ import annotations

from spa_lite.embodied.suites.base import Engine


def _config():
    from spa_lite.embodied.diffusion import DPEvalConfig

    return DPEvalConfig


def _compare(encoders, out, budget, ceiling, demo_root, progress, **sizes):
    from spa_lite.embodied.diffusion import run_dp_comparison

    tasks = sizes.pop("tasks", None)
    return run_dp_comparison(encoders, out, budget, tasks=tasks, ceiling=ceiling, demo_root=demo_root,
                             progress=progress, **sizes)


def engine() -> Engine:
    return Engine("diffusion", _config, _compare, "spa_lite.embodied.diffusion")
