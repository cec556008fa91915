"""The main study, stage by stage: `make study` runs ``python -m spa_lite.study``.

Every stage is one notebook executed by papermill into ``<out>/<stage>/`` with the
parameters of the chosen budget; ``smoke`` is the notebooks' own (seconds to a minute
each), ``default`` is the study's budget on a 2-core CPU (about an hour: the downstream stages measure
the encoders shipped with the kit, :mod:`spa_lite.zoo`), ``full`` every arm with seeds and the embodied
stage at its default budget (hours), ``paper`` the ViT-B SPA at the paper's sizes
for a CUDA machine (``--estimate`` prints its GPU-hours per pre-training point from counted FLOPs,
:mod:`spa_lite.gpu_cost`). A rerun skips finished stages
(see :func:`spa_lite.sweep.execute_point`), and the notebooks' caches (datasets, run
folders with checkpoints, per-seed probe results, per-(task, seed) rollouts) make an
interrupted stage resume where it stopped.

Parameters may refer to other stages' folders as ``{out}/<stage>``. The study ends by writing
``<out>/report.md`` and ``report.html`` (:mod:`spa_lite.study_report`: every table and figure, the
parameters, the environment and a verdict per testable finding of the paper);
``python -m spa_lite.study report --out DIR`` rewrites only the report of an existing study folder.

Before the first stage runs, every stage's parameters are checked as a sweep checks its points
(names and values, :mod:`spa_lite.sweep_grid`) and the kernel must be installed; bad input exits 2
with one line. A stage whose notebook fails stops the study with one line (exit 1): the stage, the
failing cell and its error, and the path of the executed notebook, which keeps the whole traceback.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import tyro

from spa_lite.sweep import KERNEL, check_parameters, error_line, execute_point
from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_json
from spa_lite.utils.paths import REPO_ROOT
from spa_lite.utils.validate import check_kernel

ROOT = REPO_ROOT
NOTEBOOKS = ROOT / "notebooks"
# the stages and their parameters per budget (spa_lite.study_stages), re-exported: the study's one name
from spa_lite.study_stages import BUDGETS, STAGES, Stage  # noqa: E402,F401


def _resolve(value: Any, out: Path) -> Any:
    if isinstance(value, str):
        return value.replace("{out}", str(out))
    if isinstance(value, list):
        return [_resolve(v, out) for v in value]
    if isinstance(value, dict):
        return {k: _resolve(v, out) for k, v in value.items()}
    return value


def in_budget(stage: Stage, budget: str) -> bool:
    """Whether ``budget`` runs ``stage`` (a budget maps a stage it leaves out to None)."""
    return stage.budgets.get(budget, {}) is not None


def stage_parameters(stage: Stage, budget: str, out: Path) -> dict[str, Any]:
    if budget not in BUDGETS:
        raise ValueError(f"budget={budget!r} is not allowed; choose one of {list(BUDGETS)}")
    if not in_budget(stage, budget):
        raise ValueError(f"stage={stage.name!r} is not part of budget={budget!r}; budgets that run it: "
                         f"{[b for b in BUDGETS if in_budget(stage, b)]}")
    return _resolve(dict(stage.budgets.get(budget, {})), out)


def effective_parameters(stage: Stage, budget: str, out: Path) -> dict[str, Any]:
    """The notebook's own defaults (its ``parameters`` cell) overlaid by the budget's parameters."""
    import ast

    from spa_lite.sweep_grid import notebook_parameters

    defaults = {}
    for name, p in notebook_parameters(NOTEBOOKS / stage.notebook).items():
        try:
            defaults[name] = ast.literal_eval(p["default"])
        except (ValueError, SyntaxError):
            defaults[name] = p["default"]
    return {**defaults, **stage_parameters(stage, budget, out)}


class StageFailed(RuntimeError):
    """A stage's notebook raised: the message is one line (stage, failing cell, error, executed notebook)."""


def check_stages(stages: list[Stage], budget: str, out: Path) -> list[tuple[Stage, Path, dict[str, Any]]]:
    """(stage, notebook, parameters) of every stage, each checked as a sweep checks its points — names
    against the notebook's parameters cell, values by the library's own checks
    (:func:`spa_lite.sweep_grid.validate_point`) — before the first one runs."""
    from spa_lite.sweep_grid import validate_point

    plans, errors = [], []
    for s in stages:
        nb = NOTEBOOKS / s.notebook
        params = stage_parameters(s, budget, out)
        try:
            check_parameters(nb, set(params) | {"out_dir"})
            validate_point(nb, {**params, "out_dir": str(out / s.name)})
        except ValueError as e:
            errors.append(f"stage {s.name!r}: {e}")
        plans.append((s, nb, params))
    if errors:
        more = f" (and {len(errors) - 3} more stages)" if len(errors) > 3 else ""
        raise ValueError("; ".join(errors[:3]) + more)
    return plans


def run_study(budget: str = "default", out: str | Path | None = None, only: list[str] | None = None,
              kernel: str = KERNEL) -> list[dict]:
    """Execute the study's stages in order; returns one record per stage.

    Every stage's parameters and the kernel are checked before the first stage runs (``ValueError``);
    a stage whose notebook raises stops the study with :class:`StageFailed` (one line, the executed
    notebook's path in it; the original error chained).
    """
    if budget not in BUDGETS:
        raise ValueError(f"budget={budget!r} is not allowed; choose one of {list(BUDGETS)}")
    check_kernel("kernel", kernel)
    out = Path(out) if out is not None else ROOT / "results" / "study" / budget
    names = [s.name for s in STAGES]
    for o in only or []:
        if o not in names:
            raise ValueError(f"stage={o!r} does not exist; choose from {names}")
    for o in only or []:
        stage_parameters(next(s for s in STAGES if s.name == o), budget, out)  # refuses a stage the budget leaves out
    stages = [s for s in STAGES if (not only or s.name in only) and in_budget(s, budget)]
    plans = check_stages(stages, budget, out)  # every stage's parameters before running the first one
    records = []
    try:
        for i, (s, nb, params) in enumerate(plans):
            print(f"[study {budget} {i + 1}/{len(plans)}] {s.name}", file=sys.stderr, flush=True)
            t0 = time.time()
            try:
                status = execute_point(nb, params, out / s.name, kernel=kernel)
            except BaseException as e:  # recorded, then the study stops (later stages read this one's results)
                err = error_line(e, out / s.name / "notebook.ipynb")
                records.append({"stage": s.name, "notebook": s.notebook, "status": "failed", "error": err,
                                "params": params, "seconds": round(time.time() - t0, 1)})
                if isinstance(e, Exception):
                    raise StageFailed(f"stage {s.name!r} failed: {err}") from e
                raise
            records.append({"stage": s.name, "notebook": s.notebook, "status": status,
                            "params": params, "seconds": round(time.time() - t0, 1)})
            atomic_write_json(out / "study.json", {"budget": budget, "stages": records,
                                                   "environment": environment_info()})
    finally:
        if records:
            atomic_write_json(out / "study.json", {"budget": budget, "stages": records,
                                                   "environment": environment_info()})
            from spa_lite.study_report import write_report

            paths = write_report(out)
            print(f"[study {budget}] report: {paths['md']}", file=sys.stderr, flush=True)
    return records


def pretrain_points(budget: str) -> dict[str, dict[str, Any]]:
    """The budget's pre-training runs (one per stage and seed): method, steps, batch, accumulation."""
    from spa_lite.configs import make_config

    points = {}
    for s in STAGES:
        if s.notebook != "01_pretrain.ipynb" or not in_budget(s, budget):
            continue
        p = effective_parameters(s, budget, Path("/study"))
        accum = make_config(p["method"], p["preset"], p["options"]).train.grad_accum
        for seed in p["seeds"]:
            points[f"{s.name} seed {seed}"] = {"method": p["method"], "preset": p["preset"], "views": int(p["views"]),
                                               "size": int(p["size"]), "steps": int(p["steps"]),
                                               "batch_size": int(p["batch_size"]), "grad_accum": accum}
    return points


def estimate_table(budget: str = "paper", recount: bool = False, mfu: float | None = None):
    """GPU-hours per pre-training point of ``budget`` from counted FLOPs (:mod:`spa_lite.gpu_cost`)."""
    import pandas as pd

    from spa_lite import gpu_cost as B

    mfu = B.DEFAULT_MFU if mfu is None else mfu
    pts = pretrain_points(budget)
    rows = []
    for shape in dict.fromkeys((p["method"], p["preset"], p["views"], p["size"]) for p in pts.values()):
        method, preset, views, size = shape
        rec = B.RECORDED.get(method)
        if not recount and rec is not None and (rec.preset, rec.views, rec.size) == (preset, views, size):
            count = rec
        else:  # one sample (FLOPs are linear in the batch); the trainer's batch is applied by estimate_rows
            count = B.count_step_flops(method, preset, batch_size=1, views=views, size=size)
        mine = {k: v for k, v in pts.items() if (v["method"], v["preset"], v["views"], v["size"]) == shape}
        rows += [{"method": method, **r} for r in B.estimate_rows(count, mine, mfu)]
    return pd.DataFrame(rows)


@dataclass
class StudyArgs:
    """Run (or resume) the main study: every stage's notebook at one budget, then its report."""

    budget: str = "default"
    """smoke | default | paper"""
    out: str | None = None
    """study folder (default results/study/<budget>)"""
    only: tuple[str, ...] = ()
    """run only this stage (repeatable); see --list"""
    list_stages: Annotated[bool, tyro.conf.arg(name="list")] = False
    """list the stages and their parameters"""
    kernel: str = KERNEL
    """Jupyter kernel"""
    estimate: bool = False
    """print the GPU-hours of every pre-training point of --budget from counted FLOPs, exit"""
    recount: bool = False
    """with --estimate: count the FLOPs now (paper: ~2 min, 10 GB on CPU) instead of the recorded ones"""
    mfu: float | None = None
    """with --estimate: assumed sustained share of the GPU's bf16 peak (default 0.3)"""


@dataclass
class ReportArgs:
    """Write <out>/report.md and report.html from an existing study folder."""

    out: str
    """study folder (e.g. results/study/default)"""
    n_boot: int = 2000
    """bootstrap resamples of the verdicts' intervals"""


PROG = "python -m spa_lite.study"


def main(argv: list[str] | None = None) -> int:
    from spa_lite.utils.tyro_cli import parse_cli

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["report"]:
        return report_main(argv[1:])
    args, code = parse_cli(StudyArgs, argv, prog=PROG, description=__doc__, config=(tyro.conf.UseAppendAction,))
    if args is None:
        return code
    try:
        if args.budget not in BUDGETS:
            raise ValueError(f"budget={args.budget!r} is not allowed; choose one of {list(BUDGETS)}")
        if args.estimate:
            import pandas as pd

            from spa_lite import gpu_cost as B

            table = estimate_table(args.budget, recount=args.recount, mfu=args.mfu)
            mfu = B.DEFAULT_MFU if args.mfu is None else args.mfu
            print(f"budget={args.budget}: one forward + backward counted by torch.utils.flop_counter "
                  f"(matmuls and convolutions only; grid_sample and element-wise ops are not counted, a lower bound);"
                  f"\nhours = FLOP/sample x samples/step x steps / (peak x {mfu:.0%}); bf16 dense peaks: "
                  + ", ".join(f"{g} {p / 1e12:.0f} TFLOP/s" for g, p in B.GPU_PEAK.items()))
            with pd.option_context("display.width", 200, "display.max_columns", 20):
                print(table.to_string(index=False, float_format=lambda v: f"{v:.3g}"))
            hcols = [c for c in table.columns if c.endswith(" h @ " + f"{mfu:.0%}")]
            print("total GPU-hours: " + ", ".join(f"{c.split()[0]} {table[c].sum():.3g}" for c in hcols))
            return 0
        if args.list_stages:
            out = Path(args.out or ROOT / "results" / "study" / args.budget)
            for s in STAGES:
                print(f"{s.name:24s} {s.notebook:30s} " + (str(stage_parameters(s, args.budget, out))
                      if in_budget(s, args.budget) else f"(not in budget {args.budget}; runs in "
                      f"{[b for b in BUDGETS if in_budget(s, b)]})"))
            return 0
        from spa_lite.utils.validate import check_out_dir

        check_out_dir("out", args.out)
        records = run_study(args.budget, args.out, list(args.only) or None, kernel=args.kernel)
    except ValueError as e:  # one line, no usage: the message names the parameter and what is allowed
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    except StageFailed as e:
        print(f"{PROG}: {e}", file=sys.stderr)
        return 1
    for r in records:
        print(f"{r['status']:8s} {r['seconds']:8.1f}s  {r['stage']}")
    return 0


def report_main(argv: list[str]) -> int:
    """``python -m spa_lite.study report --out DIR``: rewrite DIR/report.md and report.html only."""
    from spa_lite.study_report import write_report
    from spa_lite.utils.tyro_cli import parse_cli

    args, code = parse_cli(ReportArgs, argv, prog=f"{PROG} report")
    if args is None:
        return code
    try:
        paths = write_report(args.out, n_boot=args.n_boot)
    except ValueError as e:
        print(f"{PROG} report: error: {e}", file=sys.stderr)
        return 2
    print(paths["md"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
