"""TriFinger with a frozen encoder: CortexBench's behaviour cloning, per (task, seed), and the state ceiling.

    python -m spa_lite.embodied.trifinger_eval --encoders random:tiny zoo:mae-tiny-2k --budget default
    spa-lite trifinger --encoders random:tiny --budget smoke

The protocol (CortexBench's ``trifinger_vc``: ``bc_default.yaml``, ``algos/bc_finetune.py``, ``utils/policy.py``;
sources in ``docs/notes/cortexbench_issue14.md`` §2), not mujoco_vc's: camera60 → the frozen encoder's [CLS],
**no frame history**, the fingertip positions (9, cm) appended, and for move-cube the goal frame's embedding
(``goal_cond``); an MLP in → 2000 → 2000 → out, ReLU, no BatchNorm, PyTorch's init; MSE; AdamW with weight decay 0
(= Adam), lr 1e-4, batch 32; 100 epochs (reach, evaluated every 5) / 1000 (move, every 25), the running maximum
logged. Score: 100 × the scaled success at the episode's last step (:mod:`spa_lite.embodied.trifinger`).
``rep_to_policy``: the frozen [CLS] goes to the MLP as is (the README's ``none``; ``bc_default.yaml``'s trainable
``linear_layer`` would train a layer on the encoder's output, which the kit's frozen-encoder comparison keeps out).

Budgets: ``paper`` is CortexBench's (100 demos, 25 evaluation episodes, the per-task epochs and evaluation
period, the running max); ``default`` trains every task 100 epochs and scores the last (move's 1000 epochs are
32,000 steps of a 2000x2000 MLP at batch 32, 30-47 ms a step on one of two busy cores: 16-25 min a seed, 4-5 h for
four encoders and the ceiling; ``--epochs 1000`` runs them); the evaluation episodes are fresh starts from the task's distribution
(CortexBench replays its 25 held-out demos' starts). The state ceiling: the same BC on the privileged state
(fingertips, cube, and for move the cube's orientation and the goal).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from spa_lite.embodied.cortexbench_eval import (SuiteBudget, SuiteEvalConfig, config_from_budget, run_suite,
                                                run_suite_comparison, suite_configs, suite_main)
from spa_lite.embodied.demos import DEMO_ROOT
from spa_lite.embodied.suites.trifinger import DEFAULTS as TF_DEFAULTS, budgets as trifinger_budgets
from spa_lite.embodied.trifinger import TRIFINGER_TASKS
from spa_lite.utils.validate import check_choice

BENCHMARK = "trifinger"
SUITE = "trifinger-lite"
TASKS = tuple(TRIFINGER_TASKS)

TRIFINGER_BUDGETS: dict[str, SuiteBudget] = trifinger_budgets(TASKS)  # smoke / default / paper (suites.trifinger)


def get_trifinger_budget(name: str) -> SuiteBudget:
    check_choice("budget", name, tuple(TRIFINGER_BUDGETS))
    return TRIFINGER_BUDGETS[name]


@dataclass
class TriFingerEvalConfig(SuiteEvalConfig):
    """A TriFinger evaluation of one encoder (:class:`SuiteEvalConfig` with ``suite="trifinger"`` and CortexBench's
    TriFinger BC: no history, lr 1e-4, batch 32, the task's epochs)."""

    suite: str = "trifinger"
    tasks: list[str] | None = field(default_factory=lambda: list(TASKS))
    episodes: int = TF_DEFAULTS["episodes"]  # the protocol's values: one source, suites.trifinger.DEFAULTS
    epochs: int | None = TF_DEFAULTS["epochs"]
    eval_every: int | None = TF_DEFAULTS["eval_every"]
    score: str = TF_DEFAULTS["score"]
    batch_size: int = TF_DEFAULTS["batch_size"]
    lr: float = TF_DEFAULTS["lr"]
    history: int = TF_DEFAULTS["history"]

    @classmethod
    def from_budget(cls, budget: str, **overrides) -> "TriFingerEvalConfig":
        return config_from_budget(cls, TRIFINGER_BUDGETS, budget, **overrides)

    def __post_init__(self) -> None:
        if self.suite != "trifinger":
            raise ValueError(f"suite={self.suite!r}: TriFingerEvalConfig is TriFinger's; use SuiteEvalConfig for "
                             f"another")
        super().__post_init__()


def run_trifinger(cfg: TriFingerEvalConfig, out_dir, demo_root=DEMO_ROOT, progress: bool = True):
    return run_suite(cfg, out_dir, demo_root=demo_root, progress=progress)


def trifinger_configs(encoders, budget: str = "default", ceiling: bool = True, **overrides) -> list[TriFingerEvalConfig]:
    return suite_configs(TriFingerEvalConfig, TRIFINGER_BUDGETS, encoders, budget, ceiling, **overrides)


def run_trifinger_comparison(encoders, out_dir, budget: str = "default", ceiling: bool = True, demo_root=DEMO_ROOT,
                             progress: bool = True, experts=None, **overrides) -> dict:
    """Evaluate ``encoders`` (+ the state ceiling) on a TriFinger budget into ``out_dir/<method>/`` (resumable)."""
    return run_suite_comparison(TriFingerEvalConfig, TRIFINGER_BUDGETS, encoders, out_dir, budget, ceiling, demo_root,
                                progress, experts, **overrides)


def main(argv: list[str] | None = None) -> int:
    return suite_main(argv, "python -m spa_lite.embodied.trifinger_eval",
                      "TriFinger (CortexBench protocol) on frozen encoders + the state ceiling",
                      run_trifinger_comparison, "results/trifinger/default")


__all__ = ["BENCHMARK", "SUITE", "TASKS", "TRIFINGER_BUDGETS", "get_trifinger_budget", "TriFingerEvalConfig",
           "run_trifinger", "trifinger_configs", "run_trifinger_comparison", "main"]

if __name__ == "__main__":
    import sys

    sys.exit(main())
