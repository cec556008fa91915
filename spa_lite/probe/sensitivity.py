"""Is the instrument able to see? Positive control − random init per instrument × readout (issue 26).

An *instrument* here is one probe at one readout and one budget: the camera-pose probe with [CLS]
or the 2×2 grid, the dense depth / normal probes with the linear or the DPT head. For each, the
positive control (a ``sup-*`` release, trained on ground-truth 3D labels; :mod:`spa_lite.model.
supervised`) is compared with random init on the same held-out units (pairs grouped by scene, or
images grouped by scene), a paired scene-bootstrap interval, Holm-corrected over the table:

- **sees** — a positive control is better than random init ("seen"), resolved after Holm (each instrument is
  calibrated with the control designated for it before any run — ``sup-xyz`` for the pose probe,
  ``sup-depth`` for the dense probes — and with the other, all in one Holm family; an instrument sees when
  any of them is seen);
- **blind at this budget** — none is ("not seen"): the instrument cannot reward an encoder known to be
  good, and no verdict is drawn from it;
- **unusable** — the positive control's probe failed to fit its training data (``fit: failed``). A
  random init that failed to fit is kept as the comparison (it sits at the constant map; that is
  what "random init" scores there) and said so beside the status.

The *smallest resolvable difference* is (z₀.₉₇₅ + z₀.₈) × the paired difference's bootstrap sd (taken
from its 95 % interval as (hi − lo) / 3.92): what these very runs would detect at α = 0.05 with 80 %
power. Then the paper's question (SPA vs MAE vs random init, and the MAE→SPA arm) is asked **only on
the instruments that see**, Holm-corrected over its own table.

``python -m spa_lite.probe.sensitivity ROOT`` reads ``ROOT/pose`` (a :func:`spa_lite.probe.run.run_probes`
folder) and ``ROOT/dense`` (a :func:`spa_lite.probe.dense.run_dense_probes` folder; ``ROOT/dense_<N>``: the same probes
on N scenes, an instrument of its own), and writes
``ROOT/sensitivity.csv``, ``ROOT/question.csv`` and ``ROOT/sensitivity.md`` (generated from the data;
never edited by hand). Every ``ROOT/embodied*`` comparison folder, and every folder listed in
``ROOT/embodied_sources.txt``, holding a suite's embodied positive control (:data:`EMBODIED_POSITIVE`) and
random init adds that suite's BC row (labelled with its budget).
"""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from spa_lite.stats import add_holm, p_text, paired_difference, z_quantile
from spa_lite.utils.io import atomic_write_csv, atomic_write_text, read_json

# instrument → its positive controls, the one designated before any measurement first (issue 26: sup-xyz is
# the pose probe's upper bound, sup-depth the dense probes'); every listed one is compared with random init
# the dense probes also carry the controls' 2k snapshots: is the control seen at 2000 steps already?
POSITIVE = {"pose": ("zoo:sup-xyz-5k", "zoo:sup-depth-5k"),
            "depth": ("zoo:sup-depth-5k", "zoo:sup-xyz-5k", "zoo:sup-depth-2k", "zoo:sup-xyz-2k"),
            "normals": ("zoo:sup-depth-5k", "zoo:sup-xyz-5k", "zoo:sup-depth-2k", "zoo:sup-xyz-2k")}
BASELINE = "random:tiny"
# (a, b) pairs of the paper's question: SPA vs MAE at equal steps, MAE→SPA vs its MAE start, each vs random init
QUESTION = [("zoo:spa-tiny-5k", "zoo:mae-tiny-5k"), ("zoo:spa-tiny-2k", "zoo:mae-tiny-2k"),
            ("zoo:spa-tiny-maeinit-2k", "zoo:mae-tiny-2k"),
            ("zoo:spa-tiny-5k", "random:tiny"), ("zoo:mae-tiny-5k", "random:tiny"),
            ("zoo:spa-tiny-maeinit-2k", "random:tiny")]


@dataclass
class Instrument:
    """One probe at one readout: per row, the per-unit metric (lower is better) on shared units."""

    name: str  # "pose", "depth", "normals"
    readout: str  # "cls", "grid2x2", "linear", "dpt"
    metric: str
    values: dict[str, pd.Series] = field(default_factory=dict)  # encoder spec → metric per unit (same index)
    groups: np.ndarray | None = None  # the scene of each unit
    fits: dict[str, str] = field(default_factory=dict)
    lower_is_better: bool = True

    @property
    def key(self) -> str:
        return f"{self.name} [{self.readout}]"


def pose_instruments(folder: str | os.PathLike, metric: str = "translation_error") -> list[Instrument]:
    """The pose probe's instruments, one per pooling, from a run_probes folder (controls left out)."""
    from spa_lite.probe.tables import fit_of, pair_means

    out: dict[str, Instrument] = {}
    for d in sorted(Path(folder).glob("*/result.json")):
        r = read_json(d)
        p = r["params"]
        if p.get("control"):
            continue
        pooling = p.get("pooling") or "cls"
        inst = out.setdefault(pooling, Instrument("pose", pooling, metric))
        m = pair_means(pd.read_csv(d.parent / "pairs.csv", dtype={"scene_id": str}))[metric]
        inst.values[r["encoder"]] = m
        inst.fits[r["encoder"]] = fit_of(r)
        inst.groups = m.index.get_level_values("scene_id").to_numpy()
    return list(out.values())


def dense_label(folder: str | os.PathLike) -> str | None:
    """The budget a ``dense*`` folder's name states: ``dense`` → None (the default probe set),
    ``dense_1000`` → ``"1000 scenes"``, ``dense_<other>`` → ``"<other>"``."""
    suffix = Path(folder).name[len("dense"):].lstrip("_")
    return None if not suffix else f"{suffix} scenes" if suffix.isdigit() else suffix


def dense_instruments(folder: str | os.PathLike) -> list[Instrument]:
    """The dense probes' instruments, one per (task, head), from a run_dense_probes folder (controls left out);
    a folder named for another budget (:func:`dense_label`) labels its readouts with it, e.g. ``dpt (1000 scenes)``."""
    label = dense_label(folder)
    from spa_lite.probe.dense import METRICS, PRIMARY

    out: dict[tuple, Instrument] = {}
    for d in sorted(Path(folder).glob("*/result.json")):
        r = read_json(d)
        if r["params"].get("control"):
            continue
        task, head = r["task"], r["head"]
        m = PRIMARY[task]
        readout = head if label is None else f"{head} ({label})"
        inst = out.setdefault((task, head), Instrument(task, readout, m, lower_is_better=METRICS[task][m]))
        f = pd.read_csv(d.parent / "images.csv", dtype={"scene_id": str}).set_index(["scene_id", "image"])[m]
        inst.values[r["row"]] = f
        inst.fits[r["row"]] = r["fit"]["fit"]
        inst.groups = f.index.get_level_values("scene_id").to_numpy()
    return list(out.values())


def compare_rows(inst: Instrument, a: str, b: str, n_boot: int) -> dict:
    """a − b on the instrument's shared units, oriented so that a positive difference means a is better;
    ``failed_fit`` names the rows whose fit failed (the callers decide which of them withhold the p-value)."""
    va, vb = inst.values[a], inst.values[b]
    if not va.index.equals(vb.index):
        raise ValueError(f"{inst.key}: rows {a!r} and {b!r} were scored on different units")
    sign = -1.0 if inst.lower_is_better else 1.0  # report "how much better a is"
    d = paired_difference(sign * va.to_numpy(), sign * vb.to_numpy(), groups=inst.groups, n_boot=n_boot)
    failed = [k for k in (a, b) if inst.fits.get(k) == "failed"]
    return {"instrument": inst.name, "readout": inst.readout, "metric": inst.metric, "a": a, "b": b,
            "a_better_by": d.estimate, "lo": d.lo, "hi": d.hi, "n_scenes": d.n_units,
            "resolvable": (z_quantile(0.975) + z_quantile(0.8)) * (d.hi - d.lo) / (2 * z_quantile(0.975)),
            "p_value": d.p_value, "failed_fit": ", ".join(failed) or None}


def sensitivity_table(instruments: list[Instrument], positive: dict[str, tuple[str, ...]] | None = None,
                      baseline: str = BASELINE, n_boot: int = 2000, alpha: float = 0.05,
                      extra: list[dict] | None = None) -> pd.DataFrame:
    """Per instrument: positive control − random init (positive = the control is better), Holm over the
    table, and the label: ``sees`` / ``blind at this budget`` / ``unusable (failed fit)`` / ``not measured``.
    ``extra``: rows measured elsewhere (:func:`embodied_rows`), corrected in the same family."""
    positive = positive or POSITIVE
    rows = [dict(r) for r in (extra or [])]
    for inst in instruments:
        controls = positive.get(inst.name, ())
        controls = (controls,) if isinstance(controls, str) else controls
        for k, pc in enumerate(controls):
            if pc not in inst.values or baseline not in inst.values:
                rows.append({"instrument": inst.name, "readout": inst.readout, "metric": inst.metric, "a": pc,
                             "b": baseline, "p_value": None, "designated": k == 0,
                             "status": "not measured (positive control or random init missing)"})
                continue
            row = compare_rows(inst, pc, baseline, n_boot)
            if inst.fits.get(pc) == "failed":  # a failed baseline is still a calibration (it sits at the constant)
                row["p_value"] = None
            rows.append({**row, "designated": k == 0})
    add_holm(rows, alpha)
    for r in rows:
        if "status" in r:
            continue
        inst = next((i for i in instruments if (i.name, i.readout) == (r["instrument"], r["readout"])), None)
        if inst is None:  # an extra row: no fit check applies
            r["status"] = "seen" if r["resolved_holm"] and r["a_better_by"] > 0 else "not seen"
            continue
        if inst.fits.get(r["a"]) == "failed":
            r["status"] = "unusable (the positive control failed to fit)"
        elif r["resolved_holm"] and r["a_better_by"] > 0:
            r["status"] = "seen"
        else:
            r["status"] = "not seen"
        if inst.fits.get(baseline) == "failed":
            r["status"] += " (random init failed to fit: it sits at the constant)"
    return pd.DataFrame(rows)


def instrument_status(sensitivity: pd.DataFrame) -> dict[tuple[str, str], str]:
    """(instrument, readout) → ``sees`` (some positive control is seen), ``blind at this budget`` (a usable
    control was compared and none is seen), ``unusable`` (every control failed to fit) or ``not calibrated``."""
    out: dict[tuple[str, str], str] = {}
    for (inst, readout), g in sensitivity.groupby(["instrument", "readout"], sort=False):
        st = [str(x) for x in g["status"]]
        if any(x.startswith("seen") for x in st):
            out[(inst, readout)] = "sees"
        elif any(x.startswith("not seen") for x in st):
            out[(inst, readout)] = "blind at this budget"
        elif any(x.startswith("unusable") for x in st):
            out[(inst, readout)] = "unusable (its positive controls failed to fit)"
        else:
            out[(inst, readout)] = "not calibrated (no positive-control row)"
    return out


def question_table(instruments: list[Instrument], sensitivity: pd.DataFrame, pairs=QUESTION, n_boot: int = 2000,
                   alpha: float = 0.05, extra: list[dict] | None = None) -> pd.DataFrame:
    """The paper's comparisons on every instrument that sees (Holm over this table); blind ones are listed
    with no verdict. ``extra``: rows measured elsewhere (:func:`embodied_question_rows`), given no verdict
    when their instrument does not see and corrected in the same family when it does."""
    status = instrument_status(sensitivity)  # an instrument sees when any of its positive controls is seen
    sees = {k for k, v in status.items() if v == "sees"}
    rows = []
    for r in extra or []:
        key = (r["instrument"], r["readout"])
        if key not in sees:
            rows.append({**r, "p_value": None,
                         "verdict": f"no verdict: the instrument is {status.get(key, 'not calibrated')}"})
        else:
            rows.append({**r, "failed_fit": None})
    for inst in instruments:
        for a, b in pairs:
            if a not in inst.values or b not in inst.values:
                continue
            if (inst.name, inst.readout) not in sees:
                why = f"the instrument is {status.get((inst.name, inst.readout), 'not calibrated')}"
                rows.append({"instrument": inst.name, "readout": inst.readout, "metric": inst.metric, "a": a, "b": b,
                             "p_value": None, "verdict": f"no verdict: {why}"})
                continue
            row = compare_rows(inst, a, b, n_boot)
            if row["failed_fit"]:  # a verdict needs both fits
                row["p_value"] = None
            rows.append(row)
    add_holm(rows, alpha)
    for r in rows:
        if "verdict" in r:
            continue
        if r["failed_fit"]:
            r["verdict"] = f"no verdict: failed fit ({r['failed_fit']})"
        elif r["resolved_holm"]:
            r["verdict"] = f"{r['a'] if r['a_better_by'] > 0 else r['b']} better (resolved after Holm)"
        else:
            r["verdict"] = "not resolved after Holm"
    return pd.DataFrame(rows)


def _fmt(x, digits=3) -> str:
    """``x`` to ``digits`` significant digits; a negative zero (a difference of two zeros) prints as 0."""
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x + 0.0:.{digits}g}"


def markdown(sens: pd.DataFrame, question: pd.DataFrame, root: str) -> str:
    lines = [f"# Instrument sensitivity (generated by `python -m spa_lite.probe.sensitivity {root}`; do not edit)", "",
             "Positive control − random init on each instrument × readout: *better by* is in the metric's units, "
             "positive when the control is better; 95 % paired scene-bootstrap interval; Holm over the table. "
             "*Resolvable*: the difference these runs would detect (α 0.05, power 0.8). p `< 1/B`: no bootstrap "
             "resample crossed 0.", "",
             "| instrument | readout | metric | positive control | better by [95 % CI] | resolvable | p (Holm) | control |",
             "|---|---|---|---|---|---|---|---|"]
    for _, r in sens.iterrows():
        ci = (f"{_fmt(r.get('a_better_by'))} [{_fmt(r.get('lo'))}, {_fmt(r.get('hi'))}]"
              if "a_better_by" in r and pd.notna(r.get("a_better_by")) else "-")
        mark = " (designated)" if r.get("designated") is True else ""
        lines.append(f"| {r['instrument']} | {r['readout']} | {r['metric']} | `{r['a']}`{mark} | {ci} | "
                     f"{_fmt(r.get('resolvable'))} | {p_text(r.get('p_holm'))} | **{r['status']}** |")
    lines += ["", "## Per instrument", "", "| instrument | readout | status |", "|---|---|---|"]
    lines += [f"| {i} | {r} | **{st}** |" for (i, r), st in instrument_status(sens).items()]
    lines += ["", "## The paper's question, on the instruments that see", "",
              "| instrument | readout | a | b | a better by [95 % CI] | p (Holm) | verdict |", "|---|---|---|---|---|---|---|"]
    for _, r in question.iterrows():
        ci = (f"{_fmt(r.get('a_better_by'))} [{_fmt(r.get('lo'))}, {_fmt(r.get('hi'))}]"
              if "a_better_by" in r and pd.notna(r.get("a_better_by")) else "-")
        lines.append(f"| {r['instrument']} | {r['readout']} | `{r['a']}` | `{r['b']}` | {ci} | {p_text(r.get('p_holm'))} | "
                     f"{r['verdict']} |")
    return "\n".join(lines) + "\n"


# suite → its BC instrument's positive controls (method names in a comparison's result.json); DMC's are one a task
# (a task's state has its own width), so a DMC instrument is named by its task
EMBODIED_POSITIVE = {"metaworld": ("zoo-sup-state-metaworld-5k",),
                     "dmc": ("zoo-sup-state-dmc-reacher-5k", "zoo-sup-state-dmc-cheetah-5k"),
                     "adroit": ("zoo-sup-state-adroit-relocate-5k", "zoo-sup-state-adroit-pen-5k")}
# a DMC control's own task: its row is read only from a comparison of that task alone (its mean is the task's)
CONTROL_TASK = {"zoo-sup-state-dmc-reacher-5k": "reacher-easy", "zoo-sup-state-dmc-cheetah-5k": "cheetah-run",
                "zoo-sup-state-adroit-relocate-5k": "relocate", "zoo-sup-state-adroit-pen-5k": "pen"}
EMBODIED_BASELINE = "random-tiny"
EMBODIED_SOURCES = "embodied_sources.txt"  # ROOT/<this>: more comparison folders, one path (relative to ROOT) a line


def _comparison(folder_or_cmp) -> dict:
    from spa_lite.embodied.results import read_comparison

    return folder_or_cmp if isinstance(folder_or_cmp, dict) else read_comparison(folder_or_cmp)


def embodied_rows(folder_or_cmp) -> list[dict]:
    """Sensitivity rows of an embodied comparison (a folder, or its :func:`spa_lite.embodied.results.read_comparison`
    already read; either schema: Meta-World / kitchen / diffusion's or the CortexBench suites'): positive control −
    random init in points of the mean score, with the comparison's paired two-level interval, its resolvable
    difference (from the interval when the file does not record one) and p-value."""
    from spa_lite.embodied.results import paired_of

    cmp = _comparison(folder_or_cmp)
    rows = []
    for suite, pc in ((s, c) for s, cs in EMBODIED_POSITIVE.items() for c in cs):
        if pc not in cmp["methods"] or EMBODIED_BASELINE not in cmp["methods"]:
            continue
        iv = paired_of(cmp, pc, EMBODIED_BASELINE)
        if iv is None:
            continue
        resolvable = next((d.get("resolvable_difference") for d in cmp["differences"]
                           if {d["a"], d["b"]} == {pc, EMBODIED_BASELINE}), None)
        if resolvable is None:
            resolvable = (z_quantile(0.975) + z_quantile(0.8)) * (iv["hi"] - iv["lo"]) / (2 * z_quantile(0.975))
        tasks = sorted(cmp["methods"][pc]["tasks"])
        if pc in CONTROL_TASK and tasks != [CONTROL_TASK[pc]]:  # its mean would hold tasks it was not trained for
            continue
        what = "score" if suite == "dmc" else "success"
        task = "" if suite == "metaworld" else f" {', '.join(tasks)}"  # a DMC or Adroit control is its task's
        rows.append({"instrument": f"{suite}-bc{task} ({cmp['budget']} budget)", "readout": "cls",
                     "metric": f"{what} (points; {len(tasks)} tasks: {', '.join(tasks)})", "a": pc,
                     "b": EMBODIED_BASELINE, "a_better_by": iv["estimate"], "lo": iv["lo"], "hi": iv["hi"],
                     "n_scenes": iv.get("n_units"), "resolvable": resolvable, "p_value": iv.get("p_value"),
                     "failed_fit": None})
    return rows


def embodied_question_rows(folder_or_cmp, pairs=QUESTION) -> list[dict]:
    """The paper's pairs (:data:`QUESTION`, encoder specs) as an embodied comparison measured them: each
    pair both of whose methods it holds (a spec's method name there: ``zoo:x`` → ``zoo-x``), on the
    instrument its positive control names, with the comparison's paired interval and p-value."""
    from spa_lite.embodied.results import paired_of

    cmp = _comparison(folder_or_cmp)
    inst = next((r["instrument"] for r in embodied_rows(cmp)), None)
    if inst is None:  # no positive control: not an instrument
        return []
    rows = []
    for a, b in pairs:
        ma, mb = a.replace(":", "-"), b.replace(":", "-")
        iv = paired_of(cmp, ma, mb) if ma in cmp["methods"] and mb in cmp["methods"] else None
        if iv is None:
            continue
        rows.append({"instrument": inst, "readout": "cls", "metric": "score (points)", "a": a, "b": b,
                     "a_better_by": iv["estimate"], "lo": iv["lo"], "hi": iv["hi"], "n_scenes": iv.get("n_units"),
                     "p_value": iv.get("p_value")})
    return rows


def embodied_folders(root: str | os.PathLike) -> list[Path]:
    """``ROOT/embodied*`` comparison folders, then those listed in ``ROOT/embodied_sources.txt``."""
    root = Path(root)
    out = [d for d in sorted(root.glob("embodied*")) if (d / "result.json").is_file()]
    listed = root / EMBODIED_SOURCES
    if listed.is_file():
        for line in listed.read_text().splitlines():
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            d = (root / line).resolve()
            if not (d / "result.json").is_file():
                raise ValueError(f"{listed}: {line!r} is not a comparison folder (no result.json at {d})")
            out.append(d)
    return out


def write_report(root: str | os.PathLike, n_boot: int = 2000) -> dict[str, pd.DataFrame]:
    root = Path(root)
    insts = []
    if (root / "pose").is_dir():
        insts += pose_instruments(root / "pose")
    for d in dense_folders(root):
        insts += dense_instruments(d)
    from spa_lite.embodied.results import read_comparison

    comparisons = [read_comparison(d) for d in embodied_folders(root)]  # each read once
    extra = [r for c in comparisons for r in embodied_rows(c)]
    if not insts and not extra:
        raise ValueError(f"root={str(root)!r} holds neither pose/ nor dense/ probe results nor an embodied/ comparison")
    sens = sensitivity_table(insts, n_boot=n_boot, extra=extra)
    q = question_table(insts, sens, n_boot=n_boot, extra=[r for c in comparisons for r in embodied_question_rows(c)])
    atomic_write_csv(root / "sensitivity.csv", sens)
    atomic_write_csv(root / "question.csv", q)
    atomic_write_text(root / "sensitivity.md", markdown(sens, q, str(root)) + rows_markdown(root))
    return {"sensitivity": sens, "question": q}


def dense_folders(root: Path) -> list[Path]:
    """``dense`` first, then every ``dense_*`` folder (another budget of the same probes)."""
    return sorted((d for d in root.glob("dense*") if d.is_dir()), key=lambda d: (d.name != "dense", d.name))


def rows_markdown(root: Path) -> str:
    """Every row the tables above read: the pose probe's (fit, collapse) and the dense probes'."""
    from spa_lite.utils.markdown import md_table

    parts = []
    if (root / "pose").is_dir():
        from spa_lite.probe.run import read_results
        from spa_lite.probe.tables import probe_table

        parts += ["", "## Every pose-probe row (held-out error [95 % CI over scenes], train error, fit, collapse)", "",
                  md_table(probe_table(read_results(root / "pose")), index=False)]
    for d in dense_folders(root):
        from spa_lite.probe.dense import dense_table

        res = [read_json(p) for p in sorted(d.glob("*/result.json"))]
        label = dense_label(d)
        parts += ["", f"## Every dense-probe row{f' ({label})' if label else ''} (held-out [95 % CI over scenes], fit)",
                  "", md_table(dense_table(res).fillna("-"), index=False)]
    return "\n".join(parts) + "\n"


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) != 1 or argv[0].startswith("-"):
        print("usage: python -m spa_lite.probe.sensitivity ROOT   (ROOT holds pose/ and/or dense/)", file=sys.stderr)
        return 2
    try:
        out = write_report(argv[0])
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print((Path(argv[0]) / "sensitivity.md").read_text())
    return 0 if len(out["sensitivity"]) else 1


__all__ = ["Instrument", "POSITIVE", "instrument_status", "BASELINE", "QUESTION", "pose_instruments", "dense_instruments", "compare_rows", "dense_folders", "dense_label",
           "sensitivity_table", "question_table", "write_report", "markdown"]

if __name__ == "__main__":
    sys.exit(main())
