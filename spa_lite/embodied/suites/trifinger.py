"""TriFinger, CortexBench's protocol: reach-cube and move-cube, scaled success.

:mod:`spa_lite.embodied.trifinger`: scripted experts, CortexBench's own BC (no history, lr 1e-4, batch 32, per-task
epochs), the goal frame for move."""
from __future__ import annotations

import numpy as np

from spa_lite.embodied.suites.base import Suite, Budget
from spa_lite.utils.seed import PAPER_SEEDS


# CortexBench's TriFinger protocol where it is not mujoco_vc's: 25 episodes, no frame history, lr 1e-4, batch 32, the
# task's own epochs and evaluation period, the running maximum (SuiteEvalConfig field values; TriFingerEvalConfig's too)
DEFAULTS = {"episodes": 25, "epochs": None, "eval_every": None, "score": "max", "batch_size": 32, "lr": 1e-4,
            "history": 1}


def budgets(tasks: tuple[str, ...]) -> dict[str, Budget]:
    return {b.name: b for b in (
        Budget("smoke", tasks=("reach-cube",), demos=4, episodes=2, seeds=(100,), epochs=2, eval_every=0, score="last",
               purpose="reach-cube, 4 demos, 2 episodes, 2 epochs: seconds; resolves nothing"),
        Budget("default", tasks=tasks, demos=100, episodes=25, seeds=PAPER_SEEDS, epochs=100, eval_every=0, score="last",
               purpose="both tasks x 3 seeds x 25 episodes, 100 demos (CortexBench's counts), 100 epochs for both (move: "
                       "1000 in CortexBench) and the last epoch scored (CPU-sized)"),
        Budget("paper", tasks=tasks, demos=100, episodes=25, seeds=PAPER_SEEDS, epochs=None, eval_every=None, score="max",
               purpose="CortexBench's: 100 demos, 25 episodes, reach 100 epochs evaluated every 5, move 1000 every 25, "
                       "the running maximum reported"),
    )}


def suite() -> Suite:
    from spa_lite.embodied import trifinger as tf

    tasks = tf.TRIFINGER_TASKS
    return Suite(
        name="trifinger", benchmark="trifinger", label="trifinger-lite", tasks=tuple(tasks), runnable=tuple(tasks),
        resolve=lambda t: tf.resolve_trifinger_task(t).name, horizon=lambda t: tasks[t].horizon,
        proprio_dim=lambda t: tf.PROPRIO_DIM, make_env=lambda task, horizon: tf.TriFingerEnv(task, horizon=horizon),
        expert_id=lambda task, experts: tf.expert_id(task),
        demos=lambda cfg, task, size, root, progress, experts: tf.collect_demos(task, n=cfg.demos, size=size,
                                                                                  seed=cfg.demo_seed, root=root,
                                                                                  progress=progress),
        demo_path=lambda cfg, task, size, root, experts: tf.demo_cache_path(root, task, size, cfg.demos, cfg.demo_seed,
                                                                            tf.expert_id(task)),
        demo_summary=tf.demo_stats, score_name="100 x CortexBench's scaled success at the last step (0-100)",
        episode_outcome=lambda env, ret: {"scaled_success": float(env.scaled_success()), "return": float(ret),
                                          "score": 100.0 * float(env.scaled_success())},
        episode_columns=("scaled_success", "return"),
        raw=lambda eps: f"{np.mean([e['scaled_success'] for e in eps]):.4f}",
        bc={"hidden": 2000, "layers": 2, "batchnorm": False, "last_layer_scale": 1.0, "fused_adam": True},
        epochs=lambda t: tasks[t].bc_epochs, eval_every=lambda t: tasks[t].eval_every,
        goal_tasks=tuple(t for t in tasks if tasks[t].goal_conditioned), goal_frame=tf.goal_frame,
        budgets=budgets(tuple(tasks)), note="scaled success x 100", defaults=DEFAULTS)
