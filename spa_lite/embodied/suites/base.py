"""What the CortexBench engine (:mod:`spa_lite.embodied.cortexbench_eval`) needs to know about a suite."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from spa_lite.embodied.budgets import Budget


@dataclass(frozen=True)
class Suite:
    """One suite: its tasks, env, expert and demonstrations, proprioception, score rule, horizons and budgets."""

    name: str  # "dmc" | "adroit" | "trifinger" | ...
    benchmark: str  # results' benchmark column
    label: str  # results' suite column
    tasks: tuple[str, ...]  # every task of the suite
    runnable: tuple[str, ...]  # the tasks with an expert
    resolve: Callable[[str], str]  # a name → the short task name (raises listing the valid ones)
    horizon: Callable[[str], int]  # the protocol's policy steps per episode
    proprio_dim: Callable[[str], int]  # CortexBench's proprio: state[:k] appended to the features (0: none)
    make_env: Callable[..., Any]  # (task, horizon) → env with reset(seed) / step(a) / render(size) / close()
    expert_id: Callable[[str, Any], str]  # (task, experts folder) → the expert's id (raises without an expert)
    demos: Callable[..., list]  # (cfg, task, size, demo_root, progress, experts) → demos
    demo_path: Callable[..., Path]  # (cfg, task, size, demo_root, experts) → the demo cache file
    demo_summary: Callable[[list], dict]
    score_name: str  # what a score is, in words
    episode_outcome: Callable[[Any, float], dict]  # (env at the episode's end, return) → {score, ...}
    episode_columns: tuple[str, ...]  # the outcome's columns in episodes.csv, besides score
    raw: Callable[[list], str]  # a (task, seed)'s episodes → the value_raw column
    budgets: dict[str, Budget] = field(default_factory=dict)  # smoke / default / paper
    defaults: dict = field(default_factory=dict)  # the suite's protocol values of SuiteEvalConfig's fields
    note: str = "success %"  # what a results row's value is, in its note
    # the suite's own protocol where it is not mujoco_vc's (TriFinger): the BC policy and optimiser (BCConfig fields),
    # per-task epochs / evaluation period, and the goal-conditioned tasks with their goal frame:
    # (env, episode seed, size) → uint8 [size, size, 3], the env left at the episode's start
    bc: dict | None = None
    epochs: Callable[[str], int] | None = None
    eval_every: Callable[[str], int] | None = None
    goal_tasks: tuple[str, ...] = ()
    goal_frame: Callable[..., Any] | None = None


@dataclass(frozen=True)
class Engine:
    """How ``spa-lite eval`` runs one suite: the config class whose fields are the suite's sizes (a size it lacks is
    refused naming the flag), and its comparison of several encoders beside the state ceiling."""

    name: str
    config: Callable[[], type]  # the one-method config class (imported on call: it pulls in the simulator)
    compare: Callable[..., Any]  # (encoders, out, budget, ceiling, demo_root, progress, **sizes) → the comparison
    engine: str  # the module that trains, rolls out and writes the records


SuiteBudget = Budget  # the one budget concept (spa_lite.embodied.budgets)

__all__ = ["Suite", "SuiteBudget", "Budget", "Engine"]
