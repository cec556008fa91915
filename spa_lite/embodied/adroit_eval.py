"""Adroit with a frozen encoder: CortexBench's behaviour cloning, per (task, seed), and the state ceiling.

    python -m spa_lite.embodied.adroit_eval --encoders random:tiny zoo:mae-tiny-2k --budget default
    spa-lite adroit --encoders random:tiny --budget smoke

The protocol (VC-1's CortexBench ``mujoco_vc/visual_imitation``, ``Adroit_BC_config.yaml``; sources in
``docs/notes/cortexbench_issue14.md`` §3): ``vil_camera`` frames → the frozen encoder's [CLS] → frame history 3
fused as for Meta-World, **with proprioception** appended (relocate: the 30 arm + hand joint angles, pen: the 24
hand joints); the VC-1 BatchNorm MLP (256, 256, 256), MSE, Adam 1e-3, batch 256, 100 epochs; 100
demonstrations; 25 evaluation episodes per training seed (100, 200, 300); horizons 200 (relocate) / 100 (pen,
ended when the pen drops); an episode succeeds when the goal held on more than 25 / 20 steps, and the score is
the success rate (%). The state ceiling: the same BC on the full simulator observation (39-D relocate).

Experts (:mod:`spa_lite.embodied.adroit`): relocate's is scripted and Markov in the observation (44 / 50 on its
own starts); its demos are DART demos (σ = 0.05 on the executed action, clean labels), successful episodes only
(about 36 % of the noisy episodes). Its BC state ceiling at 100 demos is 36.7 % (20 / 20 / 70 % over the three
seeds), so the ``default`` budget keeps CortexBench's 100 demos. Pen's expert is a shipped SAC policy (56 % of 50
starts; :mod:`spa_lite.embodied.adroit`), its demos its successful episodes; without ``data/experts/adroit/pen``
pen is refused naming the fix. The evaluation itself is
:mod:`spa_lite.embodied.cortexbench_eval`, shared with DMControl, as CortexBench shares it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from spa_lite.embodied.adroit import EXPERT_TASKS
from spa_lite.embodied.cortexbench_eval import (SuiteBudget, SuiteEvalConfig, config_from_budget, run_suite,
                                                run_suite_comparison, suite_configs, suite_main)
from spa_lite.embodied.demos import DEMO_ROOT
from spa_lite.embodied.suites.adroit import DEFAULTS as ADROIT_DEFAULTS, budgets as adroit_budgets
from spa_lite.utils.validate import check_choice

BENCHMARK = "adroit"
SUITE = "adroit-lite"

ADROIT_BUDGETS: dict[str, SuiteBudget] = adroit_budgets(tuple(EXPERT_TASKS))  # smoke / default / paper (suites.adroit)


def get_adroit_budget(name: str) -> SuiteBudget:
    check_choice("budget", name, tuple(ADROIT_BUDGETS))
    return ADROIT_BUDGETS[name]


@dataclass
class AdroitEvalConfig(SuiteEvalConfig):
    """An Adroit evaluation of one encoder (:class:`SuiteEvalConfig` with ``suite="adroit"``; CortexBench's counts)."""

    suite: str = "adroit"
    tasks: list[str] | None = field(default_factory=lambda: list(EXPERT_TASKS))
    episodes: int = ADROIT_DEFAULTS["episodes"]  # the protocol's value: one source, suites.adroit.DEFAULTS

    @classmethod
    def from_budget(cls, budget: str, **overrides) -> "AdroitEvalConfig":
        return config_from_budget(cls, ADROIT_BUDGETS, budget, **overrides)

    def __post_init__(self) -> None:
        if self.suite != "adroit":
            raise ValueError(f"suite={self.suite!r}: AdroitEvalConfig is Adroit's; use SuiteEvalConfig for another")
        super().__post_init__()


def run_adroit(cfg: AdroitEvalConfig, out_dir, demo_root=DEMO_ROOT, progress: bool = True):
    return run_suite(cfg, out_dir, demo_root=demo_root, progress=progress)


def adroit_configs(encoders, budget: str = "default", ceiling: bool = True, **overrides) -> list[AdroitEvalConfig]:
    return suite_configs(AdroitEvalConfig, ADROIT_BUDGETS, encoders, budget, ceiling, **overrides)


def run_adroit_comparison(encoders, out_dir, budget: str = "default", ceiling: bool = True, demo_root=DEMO_ROOT,
                          progress: bool = True, experts=None, **overrides) -> dict:
    """Evaluate ``encoders`` (+ the state ceiling) on an Adroit budget into ``out_dir/<method>/`` (resumable)."""
    return run_suite_comparison(AdroitEvalConfig, ADROIT_BUDGETS, encoders, out_dir, budget, ceiling, demo_root,
                                progress, experts, **overrides)


def main(argv: list[str] | None = None) -> int:
    return suite_main(argv, "python -m spa_lite.embodied.adroit_eval",
                      "Adroit (CortexBench protocol) on frozen encoders + the state ceiling", run_adroit_comparison,
                      "results/adroit/default")


__all__ = ["BENCHMARK", "SUITE", "ADROIT_BUDGETS", "get_adroit_budget", "AdroitEvalConfig", "run_adroit",
           "adroit_configs", "run_adroit_comparison", "main"]

if __name__ == "__main__":
    import sys

    sys.exit(main())
