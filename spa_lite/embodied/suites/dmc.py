"""DMControl, CortexBench's protocol: 5 tasks, SAC experts, return / 10.

:mod:`spa_lite.embodied.dmc`; no proprioception."""
from __future__ import annotations

import numpy as np

from spa_lite.embodied.suites.base import Suite, Budget
from spa_lite.utils.seed import PAPER_SEEDS


def budgets(tasks: tuple[str, ...]) -> dict[str, Budget]:
    return {b.name: b for b in (
        Budget("smoke", tasks=("reacher-easy",), demos=2, episodes=1, seeds=(100,), epochs=2, eval_every=0, score="last",
               purpose="one task, 2 demos, 1 episode, 2 epochs: seconds; resolves nothing"),
        Budget("default", tasks=tasks, demos=25, episodes=10, seeds=PAPER_SEEDS, epochs=100, eval_every=0, score="last",
               purpose="the 5 tasks x 3 seeds x 10 episodes of CortexBench, 25 demos (not 100) and the last epoch scored "
                       "(CPU-sized)"),
        Budget("paper", tasks=tasks, demos=100, episodes=10, seeds=PAPER_SEEDS, epochs=100, eval_every=5, score="max",
               purpose="CortexBench's: 100 demos, 10 episodes every 5 epochs, the running maximum reported"),
    )}


def suite() -> Suite:
    from spa_lite.embodied import dmc

    def demos(cfg, task, size, root, progress, experts):
        try:
            return dmc.collect_demos(task, n=cfg.demos, size=size, seed=cfg.demo_seed, root=root, experts=experts,
                                     min_return=cfg.demo_min_return, progress=progress)
        except RuntimeError as e:
            raise ValueError(f"demo_min_return={cfg.demo_min_return}: {e}; allowed: a lower threshold, fewer demos "
                             f"or None (keep all)") from None

    return Suite(
        name="dmc", benchmark="dmc", label="dmc-lite", tasks=tuple(dmc.DMC_TASKS), runnable=tuple(dmc.DMC_TASKS),
        resolve=lambda t: dmc.resolve_dmc_task(t).name, horizon=lambda t: dmc.HORIZON, proprio_dim=lambda t: 0,
        make_env=lambda task, horizon: dmc.DMCEnv(task, horizon=horizon),
        expert_id=lambda task, experts: dmc.expert_id(task, experts), demos=demos,
        demo_path=lambda cfg, task, size, root, experts: dmc.demo_cache_path(
            root, task, size, cfg.demos, cfg.demo_seed, dmc.expert_id(task, experts), cfg.demo_min_return),
        demo_summary=dmc.demo_returns, score_name="mean episode return / 10 (0-100)",
        episode_outcome=lambda env, ret: {"return": float(ret), "score": float(ret) / 10.0},
        episode_columns=("return",), raw=lambda eps: f"{np.mean([e['return'] for e in eps]):.2f}",
        budgets=budgets(tuple(dmc.DMC_TASKS)), note="return / 10")
