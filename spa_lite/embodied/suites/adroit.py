"""Adroit, CortexBench's protocol: relocate and pen, success %.

:mod:`spa_lite.embodied.adroit`: a DAgger-distilled (or scripted) relocate expert and a SAC pen expert; the joint
angles as proprioception."""
from __future__ import annotations

import numpy as np

from spa_lite.embodied.suites.base import Suite, Budget
from spa_lite.utils.seed import PAPER_SEEDS


DEFAULTS = {"episodes": 25}  # CortexBench's Adroit episodes (SuiteEvalConfig field values; AdroitEvalConfig's too)


def budgets(tasks: tuple[str, ...]) -> dict[str, Budget]:
    return {b.name: b for b in (
        Budget("smoke", tasks=("relocate",), demos=2, episodes=1, seeds=(100,), epochs=2, eval_every=0, score="last",
               purpose="relocate, 2 demos, 1 episode, 2 epochs: seconds; resolves nothing"),
        Budget("default", tasks=tasks, demos=100, episodes=10, seeds=PAPER_SEEDS, epochs=100, eval_every=0, score="last",
               purpose="the tasks with an expert x 3 seeds x 10 episodes, CortexBench's 100 demos (its ceiling needs them), "
                       "10 episodes (CortexBench: 25) and the last epoch scored (CPU-sized)"),
        Budget("paper", tasks=tasks, demos=100, episodes=25, seeds=PAPER_SEEDS, epochs=100, eval_every=5, score="max",
               purpose="CortexBench's: 100 demos, 25 episodes every 5 epochs, the running maximum reported"),
    )}


def suite() -> Suite:
    from spa_lite.embodied import adroit

    def demos(cfg, task, size, root, progress, experts):
        try:
            return adroit.collect_demos(task, n=cfg.demos, size=size, seed=cfg.demo_seed, root=root, progress=progress)
        except RuntimeError as e:
            raise ValueError(f"demos={cfg.demos}: {e}; allowed: fewer demos") from None

    return Suite(
        name="adroit", benchmark="adroit", label="adroit-lite", tasks=tuple(adroit.ADROIT_TASKS),
        runnable=adroit.EXPERT_TASKS, resolve=lambda t: adroit.resolve_adroit_task(t).name,
        horizon=lambda t: adroit.ADROIT_TASKS[t].horizon, proprio_dim=lambda t: adroit.ADROIT_TASKS[t].proprio_dim,
        make_env=lambda task, horizon: adroit.AdroitEnv(task, horizon=horizon),
        expert_id=lambda task, experts: adroit.expert_id(task), demos=demos,
        demo_path=lambda cfg, task, size, root, experts: adroit.demo_cache_path(
            root, task, size, cfg.demos, cfg.demo_seed, adroit.expert_id(task)),
        demo_summary=adroit.demo_stats, score_name="success rate (%): goal held on more than 20 (pen) / 25 "
                                                   "(relocate) steps",
        episode_outcome=lambda env, ret: {"goal_steps": int(env.goal_steps), "success": bool(env.success()),
                                          "return": float(ret), "score": 100.0 * bool(env.success())},
        episode_columns=("goal_steps", "success", "return"),
        raw=lambda eps: f"{100 * np.mean([e['success'] for e in eps]):.2f}",
        budgets=budgets(tuple(adroit.EXPERT_TASKS)), defaults=DEFAULTS)
