"""Accumulate our Fig. 6 (camera-pose error against embodied success) over many encoders (issue 10).

    OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python scripts/fig6_zoo.py --list      # encoders, what is done
    OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python scripts/fig6_zoo.py --probe     # probe the missing ones
    OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python scripts/fig6_zoo.py             # embodied: run / resume
    .venv/bin/python scripts/fig6_zoo.py --report                                    # tables + Fig. 6 so far

At the embodied `default` budget one encoder costs about 10 CPU-minutes per task on this machine, so
the ≥ 10 points issue 10 asks for are ~9 CPU-hours: more than one sitting. Like the shipped encoders'
training (scripts/train_zoo.py), the work accumulates: every (encoder, task, seed) is cached by the
embodied runner, and a rerun goes on where the last stopped. The order is **task-major** — every
encoder on the first VC-1 task, then every encoder on the second, ... — so an interrupted run always
leaves complete comparisons on the tasks done so far, never a few encoders on all tasks.

Encoders (``encoders()``): random init at three seeds (a random ViT is the floor the paper's
encoders must clear, and its seed spread says how much a point moves by chance), the raw-pixel
control, and every shipped encoder in ``data/encoders/`` (``spa_lite.zoo``); the privileged-state
policy is the ceiling. The probe side is the controlled protocol on the 1000-scene ``objects`` set
(the study's), [CLS] pooling as the paper, one probe seed. Both caches live in ``data/fig6/`` (committed:
small JSON files, so a later sitting on another machine resumes where this one stopped).

``--report`` compares the encoders that finished the first task on the tasks every one of them has finished
(``results/zoo/fig6/report/``: results.csv, result.json with intervals and paired verdicts) and
draws Fig. 6 for them (``figures/fig6_zoo.png``), with the correlation's bootstrap
interval, and the collapse-diagnostic panel (``scripts/fig6_collapse.py``: ``figures/fig6_collapse.png``,
``data/reported/fig6_collapse/``); it refuses with fewer than three matched points.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

# The per-(encoder, task, seed) results and the probe results are small JSON files, committed under
# data/fig6 so that the accumulation survives from one sitting (and one machine) to the next.
CACHE = Path("data/fig6")
EMBODIED = CACHE / "embodied"
PROBE = CACHE / "probe"
OUT = Path("results/zoo/fig6")  # the report and the figure
PROBE_DATA = dict(family="objects", scenes=1000, views=6, size=64, seed=0, view_sampling="window", window=9)
PROBE_SETTINGS = dict(seeds=1, cfg=dict(epochs=100, batch_size=256), protocol="controlled", n_boot=2000)
BUDGET = "default"


def encoders() -> list[str]:
    from spa_lite.zoo import list_releases

    return (["random:tiny", "random:tiny:1", "random:tiny:2", "control:pixels8"]
            + [f"zoo:{name}" for name in list_releases()])


def _done_tasks(specs: list[str]) -> dict[str, list[str]]:
    """Task → the encoders (+ ceiling) with every seed of it finished."""
    from spa_lite.embodied.compare import comparison_configs

    cfgs = comparison_configs(specs, BUDGET, True, tasks="vc1")
    out = {}
    for task in cfgs[0].tasks:
        out[task] = [c.method for c in cfgs
                     if all((EMBODIED / c.method / "pairs" / f"{task}__seed{s}.json").exists() for s in c.seeds)]
    return out


def run_probe(specs: list[str]) -> None:
    from spa_lite.data import build_dataset
    from spa_lite.probe import ProbeConfig, run_probes

    data = build_dataset(**PROBE_DATA)
    probed = [s for s in specs if not s.startswith("control:")]
    run_probes(probed, data, PROBE, poolings=["cls"], controls=["constant", "pixels8"],
               seeds=PROBE_SETTINGS["seeds"], cfg=ProbeConfig(**PROBE_SETTINGS["cfg"]),
               protocol=PROBE_SETTINGS["protocol"], n_boot=PROBE_SETTINGS["n_boot"], progress=True)


def run_embodied(specs: list[str], tasks: list[str] | None) -> None:
    from spa_lite.embodied.compare import run_comparison
    from spa_lite.embodied.tasks import parse_tasks

    for task in parse_tasks(tasks or "vc1"):  # task-major: every encoder on this task before the next
        print(f"== {task}: {len(specs)} encoders + ceiling", flush=True)
        run_comparison(specs, EMBODIED, budget=BUDGET, ceiling=True, tasks=[task], progress=True)


def report(specs: list[str]) -> int:
    from spa_lite.embodied.compare import run_comparison
    from spa_lite.embodied.plots import pose_vs_success_figure
    from spa_lite.embodied.runner import method_name
    from spa_lite.plots import save_figure

    done = _done_tasks(specs)
    methods = {method_name(s): s for s in specs}
    first = next(iter(done.values()), [])  # task-major: the first task has the most encoders finished
    specs = [s for s in specs if method_name(s) in first]
    if len(specs) < 3:
        print(f"fewer than three encoders have finished the first task yet: {done}", file=sys.stderr)
        return 1
    skipped = sorted(set(methods) - {method_name(s) for s in specs})
    if skipped:
        print(f"not yet on the first task, left out: {skipped}")
    tasks = [t for t, m in done.items() if {method_name(s) for s in specs} <= set(m)]
    out = OUT / "report"
    # every (encoder, task, seed) is cached: this re-summarises, it trains nothing
    cmp = run_comparison(specs, EMBODIED, budget=BUDGET, ceiling=True, tasks=tasks, progress=False)
    out.mkdir(parents=True, exist_ok=True)
    cmp.results.to_csv(out / "results.csv", index=False)
    fig, stats, points = pose_vs_success_figure(cmp.results, [str(PROBE)])
    points.to_csv(out / "fig6_points.csv", index=False)
    print(f"tasks: {tasks}")
    print(points.to_string(index=False))
    print(stats)
    print(save_figure(fig, Path("figures") / "fig6_zoo"))  # committed beside the paper's figures
    # the collapse diagnostic beside it (issue 32): success against RankMe / variance share / pose error
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import fig6_collapse

    return fig6_collapse.main()


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--list", action="store_true", help="the encoders and the tasks each has finished")
    ap.add_argument("--probe", action="store_true", help="probe the encoders that have no probe result yet")
    ap.add_argument("--report", action="store_true", help="tables and Fig. 6 on the tasks every encoder finished")
    ap.add_argument("--tasks", default=None, help="embodied tasks in order (default: the VC-1 five)")
    a = ap.parse_args(argv)
    specs = encoders()
    if a.list:
        for task, methods in _done_tasks(specs).items():
            print(f"{task:24s} {len(methods)} done: {methods}")
        return 0
    if a.probe:
        run_probe(specs)
        return 0
    if a.report:
        return report(specs)
    run_embodied(specs, a.tasks)
    return 0


if __name__ == "__main__":
    sys.exit(main())
