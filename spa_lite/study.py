"""The main study, stage by stage: `make study` runs ``python -m spa_lite.study``.

Every stage is one notebook executed by papermill into ``<out>/<stage>/`` with the
parameters of the chosen budget; ``smoke`` is the notebooks' own (seconds to a minute
each), ``default`` is the study's budget on a 2-core CPU (about an hour: the downstream stages measure
the encoders shipped with the kit, :mod:`spa_lite.zoo`), ``full`` every arm with seeds and the embodied
stage at its default budget (hours), ``paper`` the ViT-B SPA at the paper's sizes
for a CUDA machine (``--estimate`` prints its GPU-hours per pre-training point from counted FLOPs,
:mod:`spa_lite.budget`). A rerun skips finished stages
(see :func:`spa_lite.sweep.execute_point`), and the notebooks' caches (datasets, run
folders with checkpoints, per-seed probe results, per-(task, seed) rollouts) make an
interrupted stage resume where it stopped.

Parameters may refer to other stages' folders as ``{out}/<stage>``. The study ends by writing
``<out>/report.md`` and ``report.html`` (:mod:`spa_lite.study_report`: every table and figure, the
parameters, the environment and a verdict per testable finding of the paper);
``python -m spa_lite.study report --out DIR`` rewrites only the report of an existing study folder.

Before the first stage runs, every stage's parameters are checked as a sweep checks its points
(names and values, :mod:`spa_lite.sweep_validate`) and the kernel must be installed; bad input exits 2
with one line. A stage whose notebook fails stops the study with one line (exit 1): the stage, the
failing cell and its error, and the path of the executed notebook, which keeps the whole traceback.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from spa_lite.sweep import KERNEL, check_parameters, error_line, execute_point
from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_json
from spa_lite.utils.paths import REPO_ROOT
from spa_lite.utils.validate import check_kernel

ROOT = REPO_ROOT
NOTEBOOKS = ROOT / "notebooks"
BUDGETS = ("smoke", "default", "full", "paper")


@dataclass
class Stage:
    """One notebook of the study and its parameters per budget."""

    name: str  # folder name under the study's out folder
    notebook: str  # file name under notebooks/
    budgets: dict[str, dict[str, Any]] = field(default_factory=dict)  # budget → parameters


# The default budget is sized for a 2-core CPU (measured durations are in the README); smoke leaves
# every notebook at its committed parameters. Figures of a study run go to <out>/figures, so the
# committed figures under figures/ stay as they are.
#
# Pre-training arms (issue 9), each with its held-out report and controls on 32 unseen scenes
# (the same mix built with another seed; 16 scored), two pre-training seeds where they decide a claim:
#   spa          the paper's SPA (scene box from the views' depth), seeds 0 and 1
#   spa_cameras  the same with the leak-free box (camera frusta, per-family depth range), seed 0
#   mae          MAE on the same data and steps, seeds 0 and 1
#   mae_spa      SPA started from the MAE run's encoder with layer decay 0.8 (paper App. E.2)
_DATA = dict(mix="rooms:0.25,tabletop:0.25,objects:0.25,metaworld:0.25", scenes=96, views=4, size=64)
_HELD = dict(heldout_scenes=32, heldout_seed=1, heldout_samples=16)


def _figs(stage: str) -> dict[str, str]:
    """Each stage's figures in ``<out>/figures/<stage>`` (four stages share notebook 01's figure names)."""
    return dict(fig_dir="{out}/figures/" + stage)


def _pretrain_arms(pre: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The four pre-training stages (arms above) on the shared parameters ``pre``."""
    return {
        "01_pretrain_spa": dict(method="spa", seeds=[0, 1], **pre),
        "01_pretrain_spa_cameras": dict(method="spa", seeds=[0], bounds_mode="cameras", **pre),
        "01_pretrain_mae": dict(method="mae", seeds=[0, 1], **pre),
        "01_pretrain_mae_spa": dict(method="spa", seeds=[0], init_from="{out}/01_pretrain_mae/run", layer_decay=0.8,
                                    **pre),
    }


_PRE = dict(steps=1000, batch_size=2, **_DATA, **_HELD)
_ENCODERS = ["random:tiny", "{out}/01_pretrain_mae/run", "{out}/01_pretrain_spa/run",
             "{out}/01_pretrain_spa_cameras/run", "{out}/01_pretrain_mae_spa/run"]
_CONTROLS = ["constant", "noise", "pixels8", "pose:0.1", "pose:0.3"]
# default: what fits in about an hour on 2 cores. The downstream stages measure the encoders shipped with
# the kit (spa_lite.zoo: trained for thousands of steps, once) beside random init and the study's own
# short runs; one SPA seed at the screen's 300 steps shows the controls; the embodied stage runs at the
# smoke budget (it resolves nothing: its power line says so). `full` is the whole study (hours).
_ZOO = ["zoo:mae-tiny-5k", "zoo:spa-tiny-maeinit-2k"]  # MAE's longest run; the paper's setup (MAE, then SPA)
_DEFAULT_ENCODERS = ["random:tiny", *_ZOO, "{out}/01_pretrain_mae/run", "{out}/01_pretrain_spa/run"]
_QUICK: dict[str, dict[str, Any] | None] = {
    "00_data_tour": dict(scenes=4, views=4, size=128),
    "01_pretrain_spa": dict(method="spa", seeds=[0], steps=300, batch_size=2, **_DATA, **_HELD),
    "01_pretrain_spa_cameras": None,
    "01_pretrain_mae": dict(method="mae", seeds=[0], steps=1000, batch_size=2, **_DATA, **_HELD),
    "01_pretrain_mae_spa": None,
    "02_camera_pose_probe": dict(encoders=_DEFAULT_ENCODERS, scenes=1000, views=6, size=64, epochs=100, seeds=1,
                                 batch_size=256, protocol="controlled", poolings=["cls", "grid2x2"],
                                 controls=_CONTROLS, n_boot=2000),
    "03_feature_maps": dict(encoders=_DEFAULT_ENCODERS, scenes=32, score_samples=32, n_boot=2000),
    # smoke's demos / episodes / seeds / epochs at VC-1's horizon (at smoke's 100 steps the bin-picking
    # expert never succeeds, so no demo can be kept)
    "04_embodied_eval": dict(encoders=["random:tiny", *_ZOO], budget="smoke", horizon=500, tasks=["vc1"], size=64,
                             workers=2, probe_results=["{out}/02_camera_pose_probe"]),
    "05_paper_figures": dict(),
}
# full: every pre-training arm at 1000 steps with two seeds where they decide a claim, the shipped encoders
# beside them downstream, the embodied stage at its default budget (several hours on 2 cores)
_DEFAULT: dict[str, dict[str, Any]] = {
    "00_data_tour": dict(scenes=4, views=4, size=128),
    **_pretrain_arms(_PRE),
    "02_camera_pose_probe": dict(encoders=_ENCODERS + _ZOO, scenes=1000, views=6, size=64, epochs=100, seeds=1,
                                 batch_size=256, protocol="controlled", poolings=["cls", "grid2x2"],
                                 controls=_CONTROLS, n_boot=2000),
    "03_feature_maps": dict(encoders=_ENCODERS + _ZOO, scenes=32, score_samples=32, n_boot=2000),
    "04_embodied_eval": dict(encoders=_ENCODERS[:3] + ["{out}/01_pretrain_mae_spa/run"] + _ZOO, budget="default",
                             tasks=["vc1"], size=64, workers=2, probe_results=["{out}/02_camera_pose_probe"]),
    "05_paper_figures": dict(),
}
# paper: the ViT-B SPA at the paper's sizes (App. E: 224 px; the spa-vit-b tree of spa_lite.configs: 128×128×32
# volume, 8 heads × 5 points, 512 rays per view, 72 + 24 samples; batch 2 × 8 accumulation steps) on one CUDA
# GPU with bf16 autocast (`options`: dotted keys of the config tree). 4 views per sample (the paper samples
# 1-8 frames). Pre-training, the probe (02) and the embodied evaluation (04: demo features, rollouts, BC) run on
# the GPU; the feature maps (03, 32 samples) run their frozen ViT-B on the CPU.
_PAPER_DATA = dict(mix="rooms:0.25,tabletop:0.25,objects:0.25,metaworld:0.25", scenes=1000, views=4, size=224)
_PAPER_PRE = dict(preset="vit-b", steps=20000, batch_size=2, lr=1e-4, **_PAPER_DATA, heldout_scenes=64,
                  heldout_seed=1, heldout_samples=32, options={"train.device": "cuda", "train.bf16": True})
_PAPER: dict[str, dict[str, Any]] = {
    "00_data_tour": dict(scenes=4, views=4, size=224),
    **_pretrain_arms(_PAPER_PRE),
    "02_camera_pose_probe": dict(encoders=["random:vit-b"] + _ENCODERS[1:], scenes=1000, views=6, size=224,
                                 epochs=100, seeds=3, batch_size=256, protocol="controlled",
                                 poolings=["cls", "grid2x2"], controls=_CONTROLS, n_boot=2000, device="cuda"),
    "03_feature_maps": dict(encoders=["random:vit-b"] + _ENCODERS[1:], scenes=32, size=224, score_samples=32,
                            n_boot=2000),
    "04_embodied_eval": dict(encoders=["random:vit-b", _ENCODERS[1], _ENCODERS[2], "{out}/01_pretrain_mae_spa/run"],
                             budget="paper", tasks=["vc1"], size=224, workers=8, device="cuda",
                             probe_results=["{out}/02_camera_pose_probe"]),
    "05_paper_figures": dict(),
}
# smoke: the notebooks' own parameters, but each pre-training stage runs its own method / arm
_SMOKE: dict[str, dict[str, Any]] = {
    "01_pretrain_spa_cameras": dict(bounds_mode="cameras"),
    "01_pretrain_mae": dict(method="mae"),
    "01_pretrain_mae_spa": dict(init_from="{out}/01_pretrain_mae/run", layer_decay=0.8),
}
_NOTEBOOK = {"00_data_tour": "00_data_tour.ipynb", "01_pretrain_spa": "01_pretrain.ipynb",
             "01_pretrain_spa_cameras": "01_pretrain.ipynb", "01_pretrain_mae": "01_pretrain.ipynb",
             "01_pretrain_mae_spa": "01_pretrain.ipynb", "02_camera_pose_probe": "02_camera_pose_probe.ipynb",
             "03_feature_maps": "03_feature_maps.ipynb", "04_embodied_eval": "04_embodied_eval.ipynb",
             "05_paper_figures": "05_paper_figures.ipynb"}
STAGES: list[Stage] = [
    Stage(name, nb, {"default": None if _QUICK[name] is None else {**_QUICK[name], **_figs(name)},
                     "full": {**_DEFAULT[name], **_figs(name)}, "smoke": {**_SMOKE.get(name, {}), **_figs(name)},
                     "paper": {**_PAPER[name], **_figs(name)}})
    for name, nb in _NOTEBOOK.items()
]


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

    from spa_lite.sweep_validate import notebook_parameters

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
    (:func:`spa_lite.sweep_validate.validate_point`) — before the first one runs."""
    from spa_lite.sweep_validate import validate_point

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
    """GPU-hours per pre-training point of ``budget`` from counted FLOPs (:mod:`spa_lite.budget`)."""
    import pandas as pd

    from spa_lite import budget as B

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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m spa_lite.study", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--budget", default="default", help=f"one of {list(BUDGETS)} (default: default)")
    ap.add_argument("--out", default=None, help="study folder (default results/study/<budget>)")
    ap.add_argument("--only", action="append", default=None, metavar="STAGE",
                    help="run only this stage (repeatable); see --list")
    ap.add_argument("--list", action="store_true", help="list the stages and their parameters")
    ap.add_argument("--kernel", default=KERNEL)
    ap.add_argument("--estimate", action="store_true",
                    help="print the GPU-hours of every pre-training point of --budget from counted FLOPs, exit")
    ap.add_argument("--recount", action="store_true",
                    help="with --estimate: count the FLOPs now (paper: ~2 min, 10 GB on CPU) instead of the recorded ones")
    ap.add_argument("--mfu", type=float, default=None,
                    help="with --estimate: assumed sustained share of the GPU's bf16 peak (default 0.3)")
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["report"]:
        return report_main(argv[1:])
    args = ap.parse_args(argv)
    try:
        if args.budget not in BUDGETS:
            raise ValueError(f"budget={args.budget!r} is not allowed; choose one of {list(BUDGETS)}")
        if args.estimate:
            import pandas as pd

            from spa_lite import budget as B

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
        if args.list:
            out = Path(args.out or ROOT / "results" / "study" / args.budget)
            for s in STAGES:
                print(f"{s.name:24s} {s.notebook:30s} " + (str(stage_parameters(s, args.budget, out))
                      if in_budget(s, args.budget) else f"(not in budget {args.budget}; runs in "
                      f"{[b for b in BUDGETS if in_budget(s, b)]})"))
            return 0
        from spa_lite.utils.validate import check_out_dir

        check_out_dir("out", args.out)
        records = run_study(args.budget, args.out, args.only, kernel=args.kernel)
    except ValueError as e:  # one line, no usage: the message names the parameter and what is allowed
        ap.exit(2, f"{ap.prog}: error: {e}\n")
    except StageFailed as e:
        print(f"{ap.prog}: {e}", file=sys.stderr)
        return 1
    for r in records:
        print(f"{r['status']:8s} {r['seconds']:8.1f}s  {r['stage']}")
    return 0


def report_main(argv: list[str]) -> int:
    """``python -m spa_lite.study report --out DIR``: rewrite DIR/report.md and report.html only."""
    ap = argparse.ArgumentParser(prog="python -m spa_lite.study report",
                                 description="Write <out>/report.md and report.html from an existing study folder.")
    ap.add_argument("--out", required=True, help="study folder (e.g. results/study/default)")
    ap.add_argument("--n-boot", type=int, default=2000, help="bootstrap resamples of the verdicts' intervals")
    args = ap.parse_args(argv)
    from spa_lite.study_report import write_report

    try:
        paths = write_report(args.out, n_boot=args.n_boot)
    except ValueError as e:
        ap.exit(2, f"{ap.prog}: error: {e}\n")
    print(paths["md"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
