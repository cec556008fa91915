"""CLI: ``python -m spa_lite.embodied --encoder A [--encoder B ...] --budget default --out OUT``.

Evaluates every encoder and (unless ``--no-ceiling``) the privileged-state policy with the same
demos and episode seeds into ``OUT/<method>/`` (resumable per (task, seed)), then writes
``OUT/results.csv``, ``OUT/episodes.csv`` and ``OUT/result.json`` (intervals, paired
differences with verdicts, the budget's power; :mod:`spa_lite.embodied.compare`) and prints
the tables. ``--budget`` (smoke | default | paper) sets demos, episodes, seeds, epochs and
horizon; any of those flags given explicitly wins. ``--power`` prints what each budget can
resolve and exits. ``MUJOCO_GL`` defaults to ``egl`` (headless) when unset.

``--suite`` picks the VC-1 suite(s): ``metaworld`` (default, the flags above), ``dmc`` / ``adroit`` / ``trifinger``
(:mod:`spa_lite.embodied.dmc_eval` / ``adroit_eval`` / ``trifinger_eval``, with their own budgets of the same
names), or ``vc1-all`` (also
``--tasks vc1-all``): every runnable suite into ``OUT/<suite>/``, then ``OUT/vc1.json`` and a table
with the paper's 14-task Mean S.R. (each task 1) and CortexBench's suite mean
(:mod:`spa_lite.embodied.vc1`); a mean over fewer than 14 tasks is labelled partial, and a suite that
cannot run here is named with the reason.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass

from spa_lite.embodied.cli_flags import ReadoutFlags, RunFlags, SizeFlags
from spa_lite.embodied.suites.metaworld import SMOKE_TASK  # the smoke budget's task (re-exported here)


def _encoders(a) -> list[str]:
    """The encoder specs with ``--readout`` applied (controls have no tokens: they keep their feature)."""
    from spa_lite.embodied.controls import readout_specs

    return readout_specs(list(a.encoder) or ["random:tiny"], a.readout)


@dataclass
class EmbodiedCLIArgs(RunFlags, SizeFlags, ReadoutFlags):
    """The flags of ``python -m spa_lite.embodied`` (``spa-lite embodied``): the shared embodied flags
    (:mod:`spa_lite.embodied.cli_flags`) and Meta-World's own; each size left unset is the budget's."""

    encoder: tuple[str, ...] = ()
    """run folder, checkpoint, zoo:NAME, timm:NAME, random:<preset>[:<seed>] or control:pixels8; repeat the flag for
    several (none: random:tiny)"""
    power: bool = False
    """print what every budget (or the given sizes) resolves, and exit"""
    no_ceiling: bool = False
    """skip the privileged-state policy (the ceiling)"""
    suite: str = "metaworld"
    """metaworld | dmc | adroit | trifinger | vc1-all (comma-separated)"""
    tasks: str | None = None
    """comma-separated tasks of the suite ('vc1' = Meta-World's five; 'vc1-all' = --suite vc1-all); unset: vc1
    (button-press-topdown for the smoke budget)"""
    horizon: int | None = None
    """steps per episode, <= 500 (unset: the budget's)"""
    epochs: int | None = None
    """BC epochs (unset: the budget's)"""
    camera: str | None = None
    """Meta-World camera name (unset: top_cap2)"""
    history: int | None = None
    """frame history, flare fusion (unset: 3; TriFinger's protocol 1)"""
    no_proprio: bool = False
    """do not append obs[:4]"""
    success: str | None = None
    """Meta-World success rule: final (VC-1; unset) | any"""
    eval_every: int = 0
    """also evaluate every N epochs (VC-1: 5)"""
    score: str = "last"
    """last (last epoch) | max (VC-1's running max over evaluations)"""
    n_boot: int = 2000
    """bootstrap resamples for the intervals"""
    out: str | None = None
    """output folder (required unless --power)"""


def main(argv: list[str] | None = None) -> int:
    import tyro

    from spa_lite.embodied.cli_flags import run_cli

    return run_cli(EmbodiedCLIArgs, argv, "python -m spa_lite.embodied", __doc__, _run,
                   extra=(tyro.conf.UseAppendAction,))


def _run(a: EmbodiedCLIArgs) -> int:
    """The parsed command line, run (a ValueError / FileNotFoundError is reported by ``run_cli``)."""
    import pandas as pd

    from spa_lite.embodied.budgets import BUDGETS, budget_power, power_line
    from spa_lite.embodied.compare import comparison_configs, comparison_table, difference_table, run_comparison
    from spa_lite.embodied.runner import check_demos, parse_seeds
    from spa_lite.embodied.vc1 import parse_suites
    from spa_lite.utils.validate import check_out_dir, check_range

    if a.power:
        if a.episodes is not None or a.seeds is not None:
            n_seeds = len(parse_seeds(a.seeds)) if a.seeds is not None else len(BUDGETS[a.budget].seeds)
            episodes = a.episodes if a.episodes is not None else BUDGETS[a.budget].episodes
            print(power_line(budget_power(episodes=episodes, seeds=n_seeds)))
        else:
            for name in BUDGETS:
                print(power_line(budget_power(name)))
        return 0
    if a.out is None:
        raise ValueError("out=None: give --out OUT (the output folder)")
    check_out_dir("out", a.out)
    check_range("n_boot", a.n_boot, 1, integer=True)  # before any rollout, not after all of them
    if a.tasks == "vc1-all":
        a.suite, a.tasks = "vc1-all", None
    suites = parse_suites(a.suite)
    if suites != ["metaworld"]:
        return _suites_main(a, suites)
    # smoke checks that the pipeline runs, in seconds: one task whose expert succeeds within its 100 steps
    # (as every other suite's smoke budget); bin-picking and assembly need VC-1's 500
    a.tasks = a.tasks or (SMOKE_TASK if a.budget == "smoke" else "vc1")
    sized = {k: getattr(a, k) for k in ("demos", "episodes", "seeds", "epochs", "horizon") if getattr(a, k) is not None}
    encoders = _encoders(a)
    opts = dict(tasks=a.tasks, size=a.size, camera=a.camera or "top_cap2", history=3 if a.history is None else a.history,
                proprio=not a.no_proprio, success=a.success or "final", eval_every=a.eval_every, score=a.score,
                workers=a.workers, device=a.device, **sized)
    # before anything is printed, rendered or written: every config and encoder (--size against each
    # encoder's patch size), and the expert's demos at this horizon (state-only, no rendering)
    cfgs = comparison_configs(encoders, a.budget, not a.no_ceiling, **opts)
    check_demos(cfgs[0], cfgs[0].tasks, a.demo_root)
    cmp = run_comparison(encoders, a.out, budget=a.budget, ceiling=not a.no_ceiling, demo_root=a.demo_root,
                         n_boot=a.n_boot, **opts)
    with pd.option_context("display.width", 200, "display.max_columns", 20, "display.max_colwidth", 120):
        print(f"success rate (%), 95 % interval; score: {cmp.summary['score_rule']}")
        print(comparison_table(cmp.summary).to_string())
        if cmp.summary["differences"]:
            print(difference_table(cmp.summary).to_string(index=False))
    print(cmp.summary["power"]["line"])
    return 0


def _suites_main(a, suites: list[str]) -> int:
    """``--suite`` other than metaworld alone: each runnable suite into OUT/<suite>, then the VC-1 summary."""
    from pathlib import Path

    import pandas as pd

    from spa_lite.embodied.compare import run_comparison
    from spa_lite.embodied.suites import get_engine
    from spa_lite.embodied.vc1 import SUITES, check_runnable, load_suite_episodes, summary_table, vc1_summary
    from spa_lite.utils.io import atomic_write_json

    full = a.suite in ("vc1-all", "all")
    runnable = [s for s in suites if SUITES[s].runnable] if full else suites
    check_runnable(runnable)
    if "metaworld" not in runnable:  # Meta-World's options would be silently ignored
        for flag, value, default in (("camera", a.camera, None), ("success", a.success, None),
                                     ("no_proprio", a.no_proprio, False)):
            if value != default:
                raise ValueError(f"{flag}={value!r} is a Meta-World option; suite={a.suite!r} runs {runnable}, which "
                                 f"use their protocol's camera, success rule and proprioception; allowed: leave "
                                 f"--{flag.replace('_', '-')} out, or add metaworld to --suite")
    if a.tasks is not None and len(runnable) > 1:
        raise ValueError(f"tasks={a.tasks!r} with several suites {runnable}: give --tasks with one suite only")
    encoders = _encoders(a)
    out = Path(a.out)
    common = {k: getattr(a, k) for k in ("demos", "episodes", "seeds", "epochs", "horizon", "size")
              if getattr(a, k) is not None}
    if a.eval_every:
        common["eval_every"] = a.eval_every
    if a.score != "last":
        common["score"] = a.score
    folders = {}
    for s in runnable:
        kw = dict(common, **({"tasks": a.tasks} if a.tasks else {}))
        if s == "metaworld":
            run_comparison(encoders, out / s, budget=a.budget, ceiling=not a.no_ceiling, demo_root=a.demo_root,
                           n_boot=a.n_boot, camera=a.camera or "top_cap2", history=3 if a.history is None else a.history, proprio=not a.no_proprio,
                           success=a.success or "final", workers=a.workers, device=a.device, **kw)
        else:
            if a.history is not None:
                kw["history"] = a.history
            elif s != "trifinger":
                kw["history"] = 3
            get_engine(s).compare(encoders, out / s, a.budget, not a.no_ceiling, a.demo_root, True,
                                  workers=a.workers, device="cpu" if a.device == "auto" else a.device, **kw)
        folders[s] = out / s
    summary = vc1_summary(load_suite_episodes(folders), n_boot=a.n_boot)
    summary["suites_run"] = runnable
    summary["suites_not_runnable"] = {s: SUITES[s].why for s in suites if s not in runnable}
    summary["suites_partial"] = {s: SUITES[s].why for s in runnable if SUITES[s].why}
    atomic_write_json(out / "vc1.json", summary)
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print("VC-1 scores (0-100; MW success, DMC return/10); mean (tasks) = the paper's weighting, 95 % interval")
        print(summary_table(summary).to_string())
    for s, why in summary["suites_not_runnable"].items():
        print(f"not run: {s}: {why}")
    for s, why in summary["suites_partial"].items():
        print(f"partial: {s}: {why}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
