"""DMControl with a frozen encoder: CortexBench's behaviour cloning, per (task, seed), and the state ceiling.

    python -m spa_lite.embodied.dmc_eval --encoders random:tiny zoo:mae-tiny-2k --budget default
    spa-lite dmc --encoders random:tiny --budget smoke

The protocol (VC-1's CortexBench ``mujoco_vc/visual_imitation``, ``DMC_BC_config.yaml``; sources in
``docs/notes/cortexbench_issue14.md``): camera 0 frames → the frozen encoder's [CLS] → frame history 3
fused as for Meta-World (:func:`spa_lite.embodied.policy.fuse_history`), **no proprioception**; the VC-1
BatchNorm MLP (256, 256, 256) ReLU, MSE, Adam 1e-3, batch 256, 100 epochs, embeddings precomputed once
(:mod:`spa_lite.embodied.bc`); 100 demonstrations; 10 evaluation episodes per training seed (100, 200,
300), episode ``e`` of seed ``s`` seeded ``s + e``; the score is the mean episode return ÷ 10 (0–100) —
the return on dm_control's 0–1000 scale over 500 policy steps with action repeat 2
(:mod:`spa_lite.embodied.dmc`). VC-1 evaluates every 5 epochs and logs the running maximum
(``eval_every=5, score="max"``: the ``paper`` budget); the default scores the last epoch only.

Demonstrations: our SAC experts' (``data/experts/dmc``, :mod:`spa_lite.embodied.experts`), all kept by
default (no return filter, as CortexBench keeps all; ``demo_min_return`` keeps only episodes at or above a
return — our reacher-easy expert scores ~0 on about a quarter of its starts), cached under the demo root
(``data/demos``). The **state
ceiling** (``obs_mode="state"``, method ``state-oracle``): the same policy and training on the flat
dm_control state (no history: it holds velocities), the same demos and episodes.

The evaluation is the suite-generic :mod:`spa_lite.embodied.cortexbench_eval` (CortexBench runs DMControl and
Adroit through the same ``mujoco_vc`` code); this module holds DMControl's budgets and names.

Output of :func:`run_dmc` (one method; resumable as :func:`spa_lite.embodied.runner.run_embodied`):
``pairs/<task>__seed<seed>.json`` per finished (task, seed) (atomic; a rerun skips them; other parameters
raise), ``results.csv`` (long format: benchmark ``dmc``, suite ``dmc-lite``, ``value`` = return ÷ 10,
``value_raw`` = the mean return, scale ``0-100``; :mod:`spa_lite.paper.metrics` reads it as the paper's
``appx_vc1.csv``, whose DMC task names are :data:`spa_lite.embodied.dmc.PAPER_TASK_NAMES`),
``episodes.csv`` (task, method, seed, episode, episode_seed, return, score) and ``result.json``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from spa_lite.embodied.cortexbench_eval import (CEILING, OBS_MODES, SuiteBudget, SuiteEvalConfig,  # noqa: F401
                                                close_cached_envs, config_from_budget, episode_frame, get_suite,
                                                parse_suite_tasks, run_suite, run_suite_comparison, score_intervals,
                                                suite_configs, suite_dataset, suite_main)
from spa_lite.embodied.demos import DEMO_ROOT
from spa_lite.embodied.dmc import DMC_TASKS
from spa_lite.embodied.suites.dmc import budgets as dmc_budgets
from spa_lite.utils.validate import check_choice

BENCHMARK = "dmc"
SUITE = "dmc-lite"
EPISODE_COLUMNS = ["task", "method", "seed", "episode", "episode_seed", "return", "score"]
DMCBudget = SuiteBudget


def parse_dmc_tasks(tasks) -> list[str]:
    """``"all"`` / ``"dmc"`` → the five; else each name (short or CortexBench id) → its short name."""
    return parse_suite_tasks(get_suite("dmc"), tasks)


DMC_BUDGETS: dict[str, SuiteBudget] = dmc_budgets(tuple(DMC_TASKS))  # smoke / default / paper (suites.dmc)


def get_dmc_budget(name: str) -> SuiteBudget:
    check_choice("budget", name, tuple(DMC_BUDGETS))
    return DMC_BUDGETS[name]


@dataclass
class DMCEvalConfig(SuiteEvalConfig):
    """A DMControl evaluation of one encoder (CortexBench's protocol; :class:`SuiteEvalConfig` with ``suite="dmc"``)."""

    suite: str = "dmc"
    tasks: list[str] | None = field(default_factory=lambda: list(DMC_TASKS))

    @classmethod
    def from_budget(cls, budget: str, **overrides) -> "DMCEvalConfig":
        return config_from_budget(cls, DMC_BUDGETS, budget, **overrides)

    def __post_init__(self) -> None:
        if self.suite != "dmc":
            raise ValueError(f"suite={self.suite!r}: DMCEvalConfig is DMControl's; use SuiteEvalConfig for another")
        super().__post_init__()


def dmc_dataset(demos, embs, history: int, obs_mode: str = "pixels"):
    """All demonstration steps: inputs X [N, F] (fused features, or the state) and actions Y [N, A] (no proprio)."""
    return suite_dataset(demos, embs, history, obs_mode, 0)


def run_dmc(cfg: DMCEvalConfig, out_dir, demo_root=DEMO_ROOT, progress: bool = True, experts=None):
    """Evaluate ``cfg`` into ``out_dir`` (resumable); the long-format results (one row per task, seed)."""
    return run_suite(cfg, out_dir, demo_root=demo_root, progress=progress, experts=experts)


def dmc_episode_frame(method: str, episodes):
    return episode_frame(get_suite("dmc"), method, episodes)


def dmc_configs(encoders, budget: str = "default", ceiling: bool = True, **overrides) -> list[DMCEvalConfig]:
    return suite_configs(DMCEvalConfig, DMC_BUDGETS, encoders, budget, ceiling, **overrides)


def run_dmc_comparison(encoders, out_dir, budget: str = "default", ceiling: bool = True, demo_root=DEMO_ROOT,
                       progress: bool = True, experts=None, **overrides) -> dict:
    """Evaluate ``encoders`` (+ the state ceiling) on a DMC budget into ``out_dir/<method>/`` (resumable)."""
    return run_suite_comparison(DMCEvalConfig, DMC_BUDGETS, encoders, out_dir, budget, ceiling, demo_root, progress,
                                experts, **overrides)


close_dmc_cached = close_cached_envs


def main(argv: list[str] | None = None) -> int:
    return suite_main(argv, "python -m spa_lite.embodied.dmc_eval",
                      "DMControl (CortexBench protocol) on frozen encoders + the state ceiling", run_dmc_comparison,
                      "results/dmc/default")


__all__ = ["BENCHMARK", "SUITE", "CEILING", "DMC_BUDGETS", "DMCBudget", "get_dmc_budget", "DMCEvalConfig",
           "parse_dmc_tasks", "dmc_dataset", "run_dmc", "dmc_episode_frame", "dmc_configs", "run_dmc_comparison",
           "score_intervals", "close_dmc_cached", "main"]

if __name__ == "__main__":
    import sys

    sys.exit(main())
