"""VC-1's CortexBench as the SPA paper uses it: four suites, 14 tasks, one Mean S.R. over them.

The paper's VC-1 table (``data/paper/appx_vc1.csv``) has Adroit (AD: Relocate, Pen), Meta-World (MW:
the five of :data:`spa_lite.embodied.tasks.VC1_METAWORLD_TASKS`), DMControl (DMC: the five of
:data:`spa_lite.embodied.dmc.DMC_TASKS`) and TriFinger (TF: Reach Cube, Move Cube), and its Mean S.R.
is "the average success rate across all tasks": every one of the 14 tasks weighs 1, so the suites
weigh 2 / 5 / 5 / 2 (:func:`spa_lite.paper.metrics.mean_success_rate` with ``weighting="tasks"``).
CortexBench's own model card averages the *suites* instead (each suite once; see
``docs/notes/cortexbench_issue14.md`` §4). Both are computed here, labelled, never mixed.

A suite's score per episode is on 0–100: Meta-World and Adroit success (0 or 100 per episode), DMC
return ÷ 10. A suite may be runnable for part of its tasks (Adroit: relocate; pen has no expert yet): the
missing tasks are listed per method. :func:`episode_scores` turns each suite's ``episodes.csv`` into that one column;
:func:`vc1_summary` gives per method the tasks it has, the missing ones, the paper-weighted mean
with a two-level bootstrap interval (training seeds, then episodes, inside each task; tasks are the
strata, so each task weighs 1 exactly as the paper's mean), the per-suite means, CortexBench's
equal-suite mean, and every pair's **paired** difference on the tasks both have. A mean over fewer
than the 14 tasks is reported as *partial*, with the tasks it covers: it is not the paper's number.

Suites the kit cannot run yet (:data:`SUITES` ``runnable=False``) say why; asking to run one fails at
once, naming it, rather than silently leaving it out.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from spa_lite.utils.validate import check_range


@dataclass(frozen=True)
class VC1Suite:
    """One CortexBench suite as the paper's VC-1 table has it."""

    name: str  # the kit's name
    code: str  # the paper's suite column in appx_vc1.csv
    tasks: tuple[str, ...]  # the kit's task names, in the paper's order
    paper_names: tuple[str, ...]  # the same tasks as appx_vc1.csv names them
    runnable: bool
    why: str = ""  # for a suite that is not runnable: what is missing


def _suites() -> dict[str, VC1Suite]:
    from spa_lite.embodied.adroit import expert_tasks
    from spa_lite.embodied.dmc import DMC_TASKS, PAPER_TASK_NAMES
    from spa_lite.embodied.tasks import VC1_METAWORLD_TASKS

    mw_names = tuple(t.replace("-", " ").title() for t in VC1_METAWORLD_TASKS)
    return {s.name: s for s in (
        VC1Suite("adroit", "AD", ("relocate", "pen"), ("Relocate", "Pen"), True,
                 "" if "pen" in expert_tasks() else "relocate only: pen has no expert shipped (spa_lite.embodied.adroit)"),
        VC1Suite("metaworld", "MW", VC1_METAWORLD_TASKS, mw_names, True),
        VC1Suite("dmc", "DMC", tuple(DMC_TASKS), tuple(PAPER_TASK_NAMES[t] for t in DMC_TASKS), True),
        VC1Suite("trifinger", "TF", ("reach-cube", "move-cube"), ("Reach Cube", "Move Cube"), True),
    )}


SUITES: dict[str, VC1Suite] = _suites()
SUITE_ORDER = ("adroit", "metaworld", "dmc", "trifinger")  # the paper's column order
N_TASKS = sum(len(s.tasks) for s in SUITES.values())  # 14
ALL = ("vc1-all", "all")
SCORE_COLUMNS = ["suite", "task", "method", "seed", "episode_seed", "score"]


def parse_suites(suites) -> list[str]:
    """``"vc1-all"`` / ``"all"`` → the four suites; else comma-separated names, each checked."""
    if isinstance(suites, str):
        items = [s.strip() for s in suites.split(",") if s.strip()]
    elif isinstance(suites, (list, tuple)):
        items = list(suites)
    else:
        raise ValueError(f"suite={suites!r} must be a comma-separated string or a list of suite names")
    if not items:
        raise ValueError(f"suite={suites!r} is empty; allowed: {list(SUITE_ORDER)} or 'vc1-all'")
    out: list[str] = []
    for s in items:
        names = SUITE_ORDER if s in ALL else (s,)
        for n in names:
            if n not in SUITES:
                raise ValueError(f"suite={s!r} is not a VC-1 suite; allowed: {list(SUITE_ORDER)} or 'vc1-all'")
            if n not in out:
                out.append(n)
    return out


def check_runnable(suites: list[str]) -> None:
    """Refuse, naming it, a suite the kit cannot evaluate yet."""
    bad = [s for s in suites if not SUITES[s].runnable]
    if bad:
        why = "; ".join(f"{s}: {SUITES[s].why}" for s in bad)
        ok = [s for s in SUITE_ORDER if SUITES[s].runnable]
        raise ValueError(f"suite(s) {bad} cannot be evaluated by this kit yet ({why}); runnable: {ok}")


def paper_task_name(suite: str, task: str) -> str:
    s = SUITES[suite]
    if task not in s.tasks:
        raise ValueError(f"task={task!r} is not a VC-1 {suite} task; allowed: {list(s.tasks)}")
    return s.paper_names[s.tasks.index(task)]


def episode_scores(suite: str, episodes: pd.DataFrame) -> pd.DataFrame:
    """One suite's ``episodes.csv`` → columns :data:`SCORE_COLUMNS`, ``score`` on 0–100 (success × 100, or a
    DMC return ÷ 10); tasks outside the paper's VC-1 set are dropped (they are not part of its mean)."""
    if suite not in SUITES:
        raise ValueError(f"suite={suite!r} is not a VC-1 suite; allowed: {list(SUITE_ORDER)}")
    need = ["task", "method", "seed", "episode_seed"]
    scored = suite in ("dmc", "adroit", "trifinger")  # the CortexBench suites write a 0-100 score per episode
    need.append("score" if scored else "success")
    miss = [c for c in need if c not in episodes.columns]
    if miss:
        raise ValueError(f"episodes of suite={suite!r} lack columns {miss}")
    e = episodes[episodes["task"].isin(SUITES[suite].tasks)].copy()
    if not scored:
        e["score"] = 100.0 * e["success"].astype(str).str.lower().isin(("true", "1", "1.0")).astype(float)
    e["suite"] = suite
    return e[SCORE_COLUMNS].reset_index(drop=True)


def to_paper_frame(scores: pd.DataFrame) -> pd.DataFrame:
    """Per (suite, task, method, seed) mean score in the paper's long format (benchmark ``VC-1``, the paper's
    suite codes and task names), for :mod:`spa_lite.paper.metrics` and for tables beside the paper's rows."""
    g = scores.groupby(["suite", "task", "method", "seed"], sort=False)["score"].mean().reset_index()
    return pd.DataFrame({"benchmark": "VC-1", "suite": [SUITES[s].code for s in g.suite],
                         "task": [paper_task_name(s, t) for s, t in zip(g.suite, g.task)], "method": g.method,
                         "seed": g.seed.astype(int), "view": "", "value": g.score, "value_raw": "", "scale": "0-100",
                         "note": "ours"})


def _folder_tasks(folder) -> tuple[Path, list[str] | None]:
    """``"DIR"`` → (DIR, None); ``"DIR:task1,task2"`` → (DIR, those tasks only): a folder's episodes of some tasks
    (e.g. without the rows a later run on a retrained expert supersedes). An existing path is never split."""
    text = str(folder)
    if Path(text).exists() or ":" not in text:
        return Path(text), None
    head, _, tail = text.rpartition(":")
    return Path(head), [t.strip() for t in tail.split(",") if t.strip()]


def load_suite_episodes(folders: dict) -> pd.DataFrame:
    """``{suite: comparison folder or a list of them}`` (each with an ``episodes.csv``, as :func:`run_comparison` /
    :func:`spa_lite.embodied.dmc_eval.run_dmc_comparison` write; several folders of one suite hold other tasks or
    methods, e.g. runs made at different times; ``DIR:task1,task2`` takes those tasks of a folder only) → one
    scores frame over the suites. An episode found twice (method, task, seed, episode seed) is refused."""
    frames = []
    for suite, given in folders.items():
        if suite not in SUITES:
            raise ValueError(f"suite={suite!r} is not a VC-1 suite; allowed: {list(SUITE_ORDER)}")
        for folder in [given] if isinstance(given, (str, Path)) else list(given):
            folder, tasks = _folder_tasks(folder)
            p = Path(folder) / "episodes.csv"
            if not p.is_file():
                raise ValueError(f"{suite}={str(folder)!r} holds no episodes.csv (a finished comparison folder is "
                                 f"needed)")
            ep = pd.read_csv(p)
            if tasks is not None:
                missing = sorted(set(tasks) - set(ep["task"]))
                if missing:
                    raise ValueError(f"{suite}={str(folder)!r}:{','.join(tasks)} names tasks the folder does not "
                                     f"hold: {missing}; allowed: {sorted(set(ep['task']))}")
                ep = ep[ep["task"].isin(tasks)]
            frames.append(episode_scores(suite, ep))
    if not frames:
        raise ValueError("folders is empty: give at least one suite's comparison folder")
    out = pd.concat(frames, ignore_index=True)
    dup = out.duplicated(["suite", "method", "task", "seed", "episode_seed"])
    if dup.any():
        raise ValueError(f"folders={folders!r} hold {int(dup.sum())} episodes twice, e.g. "
                         f"{out.loc[dup, ['suite', 'method', 'task', 'seed', 'episode_seed']].iloc[0].to_dict()}")
    return out


def vc1_summary(scores: pd.DataFrame, n_boot: int = 2000, level: float = 0.95, seed: int = 0) -> dict:
    """Per method: tasks covered / missing, the paper-weighted mean (each task 1) with its interval, the
    per-suite means, CortexBench's equal-suite mean; per pair: the paired difference on shared tasks."""
    from spa_lite.embodied.stats import hierarchical_bootstrap
    from spa_lite.stats import verdict

    check_range("n_boot", n_boot, 100, integer=True)
    if scores.empty:
        raise ValueError("scores is empty: no VC-1 episodes to summarise")
    s = scores.copy()
    s["unit"] = s["suite"] + "/" + s["task"]
    s["cluster"] = s["unit"] + "/" + s["seed"].astype(str)
    every = [f"{n}/{t}" for n in SUITE_ORDER for t in SUITES[n].tasks]
    methods = list(dict.fromkeys(s["method"]))
    out: dict = {"n_tasks_vc1": N_TASKS, "weighting": {
        "paper": "mean over tasks, each task 1 (AD 2, MW 5, DMC 5, TF 2) - the SPA paper's Mean S.R.",
        "cortexbench": "mean over suites, each suite 1 - CortexBench's model card"},
        "interval_method": "two-level bootstrap inside each task (training seeds, then episodes); tasks are strata",
        "methods": {}, "differences": []}
    for m in methods:
        sm = s[s.method == m]
        have = [u for u in every if u in set(sm.unit)]
        iv = hierarchical_bootstrap(sm["score"].to_numpy(), sm["unit"].to_numpy(), sm["cluster"].to_numpy(),
                                    n_boot, level, seed)
        per_suite = {}
        for n in SUITE_ORDER:
            ss = sm[sm.suite == n]
            if len(ss):
                per_suite[n] = {"mean": float(ss.groupby("task")["score"].mean().mean()),
                                "tasks": int(ss["task"].nunique()), "of": len(SUITES[n].tasks)}
        out["methods"][m] = {
            "tasks": have, "missing": [u for u in every if u not in have], "complete": len(have) == N_TASKS,
            "paper_mean": iv.as_dict(), "per_suite": per_suite,
            "cortexbench_mean": float(np.mean([v["mean"] for v in per_suite.values()])),
            "label": ("VC-1 Mean S.R. (14 tasks)" if len(have) == N_TASKS
                      else f"partial: {len(have)} of {N_TASKS} tasks - not the paper's Mean S.R.")}
    wide = s.pivot_table(index=["unit", "cluster", "episode_seed"], columns="method", values="score", sort=False)
    for i, a in enumerate(methods):
        for b in methods[i + 1:]:
            both = wide[[a, b]].dropna()
            if both.empty:
                continue
            diff, units = (both[a] - both[b]).to_numpy(), both.index.get_level_values("unit").to_numpy()
            clusters = both.index.get_level_values("cluster").to_numpy()
            d = hierarchical_bootstrap(diff, units, clusters, n_boot, level, seed)
            suites = np.array([u.split("/")[0] for u in units])
            per_suite = {n: hierarchical_bootstrap(diff[suites == n], units[suites == n], clusters[suites == n],
                                                   n_boot, level, seed).as_dict()
                         for n in SUITE_ORDER if (suites == n).any()}
            out["differences"].append({"a": a, "b": b, "tasks": sorted(set(units)),
                                       "difference": d.as_dict(), "verdict": verdict(d, a, b, lower_is_better=False),
                                       "per_suite": per_suite,  # the same paired difference inside each suite
                                       "unit": "points of the task-weighted mean score (0-100)"})
    return out


def summary_table(summary: dict) -> pd.DataFrame:
    """One row per method: the per-suite means, the paper-weighted mean [interval], coverage."""
    rows = []
    for m, v in summary["methods"].items():
        r = {"method": m}
        for n in SUITE_ORDER:
            ps = v["per_suite"].get(n)
            r[SUITES[n].code] = f"{ps['mean']:.1f} ({ps['tasks']}/{ps['of']})" if ps else "-"
        pm = v["paper_mean"]
        r["mean (tasks)"] = f"{pm['estimate']:.1f} [{pm['lo']:.1f}, {pm['hi']:.1f}]"
        r["mean (suites)"] = f"{v['cortexbench_mean']:.1f}"
        r["tasks"] = f"{len(v['tasks'])}/{summary['n_tasks_vc1']}"
        rows.append(r)
    return pd.DataFrame(rows).set_index("method")


def vc1_chart(summary: dict, title: str | None = None):
    """Per method: each suite's mean (markers) and the paper-weighted mean over the tasks it has (bar, 95 %
    interval); the x label says how many of the 14 tasks the means cover."""
    import matplotlib.pyplot as plt

    methods = list(summary["methods"])
    fig, ax = plt.subplots(figsize=(1.2 + 1.1 * len(methods), 3.6))
    x = np.arange(len(methods))
    est = np.array([summary["methods"][m]["paper_mean"]["estimate"] for m in methods])
    lo = np.array([summary["methods"][m]["paper_mean"]["lo"] for m in methods])
    hi = np.array([summary["methods"][m]["paper_mean"]["hi"] for m in methods])
    ax.bar(x, est, color="#c8d6e5", edgecolor="#34495e", label="mean over tasks (paper's weighting)")
    ax.errorbar(x, est, yerr=[est - lo, hi - est], fmt="none", ecolor="#34495e", capsize=3, lw=1)
    marks = {"adroit": "^", "metaworld": "o", "dmc": "s", "trifinger": "D"}
    for k, n in enumerate(SUITE_ORDER):
        ys = [summary["methods"][m]["per_suite"].get(n, {}).get("mean", np.nan) for m in methods]
        if not np.all(np.isnan(ys)):
            ax.scatter(x + (k - 1.5) * 0.12, ys, marker=marks[n], s=22, zorder=3, label=f"{SUITES[n].code} suite mean")
    cover = sorted({len(v["tasks"]) for v in summary["methods"].values()})
    ax.set_xticks(x, methods, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("score (0-100)")
    ax.set_xlabel(f"method (tasks covered: {'/'.join(map(str, cover))} of {summary['n_tasks_vc1']})")
    ax.set_ylim(-3, 100)  # a suite mean of 0 stays visible above the axis
    ax.axhline(0, color="#34495e", lw=0.6)
    ax.legend(fontsize=7, loc="upper left", frameon=False)
    ax.set_title(title or "VC-1 suites run here: AD success %, MW success %, DMC return / 10, TF scaled success "
                 "x 100", fontsize=9)
    fig.tight_layout()
    return fig


@dataclass
class VC1Args:
    """The VC-1 summary of finished comparison folders (each with an ``episodes.csv``), written to ``OUT/vc1.json``
    and a chart; a folder may name the tasks to take from it as ``DIR:task1,task2``."""

    out: str
    """output folder"""
    adroit: tuple[str, ...] = ()
    """finished Adroit comparison folder(s)"""
    metaworld: tuple[str, ...] = ()
    """finished Meta-World comparison folder(s)"""
    dmc: tuple[str, ...] = ()
    """finished DMControl comparison folder(s)"""
    trifinger: tuple[str, ...] = ()
    """finished TriFinger comparison folder(s)"""
    methods: str | None = None
    """comma-separated methods to keep (default: all)"""
    n_boot: int = 2000
    """bootstrap resamples"""
    figure: str | None = None
    """figure path without suffix (default: OUT/vc1)"""


assert tuple(f for f in VC1Args.__dataclass_fields__ if f in SUITES) == SUITE_ORDER  # one flag per suite, in order


def main(argv: list[str] | None = None) -> int:
    """``python -m spa_lite.embodied.vc1 --metaworld DIR --dmc DIR [--adroit DIR] --out OUT``."""
    import sys

    from spa_lite.plots import save_figure
    from spa_lite.utils.io import atomic_write_json
    from spa_lite.utils.tyro_cli import parse_cli

    a, code = parse_cli(VC1Args, argv, prog="python -m spa_lite.embodied.vc1", description=VC1Args.__doc__)
    if a is None:
        return code
    try:
        from spa_lite.utils.validate import check_out_dir, check_range

        check_out_dir("out", a.out)
        check_range("n_boot", a.n_boot, 1, integer=True)
        folders = {n: list(getattr(a, n)) for n in SUITE_ORDER if getattr(a, n)}
        scores = load_suite_episodes(folders)
        if a.methods:
            keep = [m.strip() for m in a.methods.split(",") if m.strip()]
            missing = [m for m in keep if m not in set(scores.method)]
            if missing:
                raise ValueError(f"methods={missing} are not in the folders; present: {sorted(set(scores.method))}")
            scores = scores[scores.method.isin(keep)]
        summary = vc1_summary(scores, n_boot=a.n_boot)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    summary["folders"] = {k: [str(x) for x in v] for k, v in folders.items()}
    out = Path(a.out)
    atomic_write_json(out / "vc1.json", summary)
    save_figure(vc1_chart(summary), a.figure or out / "vc1", pdf=True)
    print(summary_table(summary).to_string())
    for d in summary["differences"]:
        print(d["verdict"])
    return 0


__all__ = ["VC1Suite", "SUITES", "SUITE_ORDER", "N_TASKS", "parse_suites", "check_runnable", "paper_task_name",
           "episode_scores", "to_paper_frame", "load_suite_episodes", "vc1_summary", "summary_table", "vc1_chart", "main"]

if __name__ == "__main__":
    import sys

    sys.exit(main())
