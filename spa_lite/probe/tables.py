"""Tables of probe results: intervals over held-out scenes, control rows, paired differences.

- :func:`format_table` — the paper's tab:camera-pose shape (mean ± std over probe seeds).
- :func:`probe_table` — one row per (encoder, pooling) or control: held-out error with its 95 %
  interval over held-out scenes, train error beside it, seeds and epochs; controls first.
- :func:`paired_differences` — "A better than B" only from here: the per-pair errors of two rows
  on the *same* held-out pairs (averaged over probe seeds), their difference bootstrapped over
  held-out scenes (:func:`spa_lite.stats.paired_difference`), and :func:`spa_lite.stats.verdict`;
  Holm-corrected over the table's comparisons (``p_holm``, ``holm``); rows whose probe failed to fit
  its training pairs (``fit: failed``, :func:`spa_lite.probe.protocol.fit_status`) are skipped, named.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from spa_lite.stats import add_holm, bootstrap_ci, paired_difference, verdict
from spa_lite.utils.io import read_json

METRICS = ("translation_error", "translation_error_m", "rotation_error_rad", "rotation_error_deg")
PAIR_KEY = ["scene_id", "view_a", "view_b"]  # one held-out pair
CONTROL_ORDER = ("constant", "noise", "pixels8", "pose")


def display_name(name: str) -> str:
    """A short label for tables and figures: ``random:...`` as is, a path by its run folder's name."""
    from spa_lite.model.registry import display_name as name_of

    return name_of(name)


def result_label(result: dict) -> str:
    """A row's name: a control's description, else the encoder's short name with ``[pooling]``
    unless the pooling is the paper's [CLS] (so cls-only tables read as before)."""
    params = result.get("params", {})
    control = params.get("control")
    if control:
        from spa_lite.probe.controls import parse_control

        return parse_control(control).label
    pooling = params.get("pooling", "cls")
    base = display_name(result["encoder"])
    return base if pooling in (None, "cls") else f"{base} [{pooling}]"


def _order(results: Sequence[dict]) -> list[dict]:
    """Controls first (constant, noise, pixels, pose by σ), then encoders in the given order."""
    from spa_lite.probe.controls import parse_control

    def key(ir):
        i, r = ir
        c = r.get("params", {}).get("control")
        if not c:
            return (1, 0, 0.0, i)
        pc = parse_control(c)
        return (0, CONTROL_ORDER.index(pc.kind), pc.sigma, i)

    return [r for _, r in sorted(enumerate(results), key=key)]


def pair_means(pairs: pd.DataFrame, scale: float | None = None) -> pd.DataFrame:
    """Per held-out pair, errors averaged over probe seeds (index: scene_id, view_a, view_b)."""
    df = pairs.copy()
    df["scene_id"] = df["scene_id"].astype(str)
    if scale is not None:
        df["translation_error_m"] = df["translation_error"] * scale
    cols = [m for m in METRICS if m in df.columns]
    return df.groupby(PAIR_KEY, sort=True)[cols].mean()


def pair_intervals(pairs: pd.DataFrame, scale: float, n_boot: int = 2000, level: float = 0.95,
                   seed: int = 0) -> dict[str, dict]:
    """``{metric: Interval.as_dict()}``: held-out pairs' seed-averaged errors, bootstrapped over scenes."""
    m = pair_means(pairs, scale)
    groups = m.index.get_level_values("scene_id").to_numpy()
    return {k: bootstrap_ci(m[k].to_numpy(), groups=groups, n_boot=n_boot, level=level, seed=seed).as_dict()
            for k in METRICS}


def summary_frame(results: Sequence[dict]) -> pd.DataFrame:
    """Long frame: encoder, pooling, metric, mean, std, n_seeds, interval, train error, mean predictor."""
    rows = []
    for r in results:
        for m in METRICS:
            iv = r.get("interval", {}).get(m, {})
            rows.append({"encoder": r["encoder"], "label": result_label(r),
                         "pooling": r.get("params", {}).get("pooling", "cls"), "metric": m,
                         "mean": r[m]["mean"], "std": r[m]["std"], "n_seeds": len(r[m]["per_seed"]),
                         "ci_estimate": iv.get("estimate", np.nan), "ci_lo": iv.get("lo", np.nan),
                         "ci_hi": iv.get("hi", np.nan), "ci_scenes": iv.get("n_units", np.nan),
                         "train_error": (r.get("train_error") or {}).get(m, np.nan),
                         "mean_predictor": r["mean_predictor"][m], "fit": fit_of(r)})
    return pd.DataFrame(rows)


def format_table(results: Sequence[dict], digits: int = 2) -> pd.DataFrame:
    """The paper's tab:camera-pose shape: rows Trans. (×1e-2), Rot. (×1e-1 rad), Rot. (deg); columns encoders.

    Cells are "mean±std" over seeds, scaled like the paper's table header says.
    """
    rows = {"Trans. (×e-2, norm.)": ("translation_error", 1e2), "Rot. (×e-1, rad)": ("rotation_error_rad", 1e1),
            "Rot. (deg)": ("rotation_error_deg", 1.0)}
    table = {}
    for r in results:
        table[result_label(r)] = [f"{r[m]['mean'] * k:.{digits}f}±{r[m]['std'] * k:.{digits}f}" for m, k in rows.values()]
        table.setdefault("mean predictor", [f"{r['mean_predictor'][m] * k:.{digits}f}" for m, k in rows.values()])
    df = pd.DataFrame(table, index=list(rows))
    cols = [c for c in df.columns if c != "mean predictor"] + ["mean predictor"]
    return df[cols]


def probe_table(results: Sequence[dict], digits: int = 1) -> pd.DataFrame:
    """One row per result (controls first): held-out error [95 % interval over scenes] and train error.

    Translation ×10⁻² in normalised units, rotation in degrees; ``seeds`` probe seeds, ``epochs``
    the best epoch per seed (early stopping) or the epochs run.
    """
    out = []
    for r in _order(results):
        p = r.get("params", {})
        row = {"row": result_label(r), "kind": "control" if p.get("control") else "encoder",
               "pooling": p.get("pooling") or "-"}
        for m, k, head in (("translation_error", 1e2, "trans. ×10⁻²"), ("rotation_error_deg", 1.0, "rot. °")):
            iv = r["interval"][m]
            row[f"{head} held-out"] = f"{iv['estimate'] * k:.{digits}f} [{iv['lo'] * k:.{digits}f}, {iv['hi'] * k:.{digits}f}]"
            row[f"{head} train"] = f"{r['train_error'][m] * k:.{digits}f}" if r.get("train_error") else "-"
        row["seeds"] = len(r["translation_error"]["per_seed"])
        ep = r.get("epochs", {}).get("best", [])
        row["epochs"] = "/".join(map(str, ep)) if ep else "-"
        row["held-out scenes"] = r["interval"]["translation_error"]["n_units"]
        row["fit"] = fit_of(r)
        c = r.get("collapse")
        row["RankMe cls/patch"] = f"{c['cls']['rankme']:.1f}/{c['patch']['rankme']:.1f}" if c else "-"
        row["var. share cls/patch"] = f"{c['cls']['variance_share']:.3f}/{c['patch']['variance_share']:.3f}" if c else "-"
        out.append(row)
    return pd.DataFrame(out)


def control_checks(results: Sequence[dict], metrics: Sequence[str] = ("translation_error", "rotation_error_deg")
                   ) -> pd.DataFrame:
    """The sanity checks a probe table must pass, per metric, from its control rows:

    - ``noise ≈ constant``: the noise control's held-out error lies inside the constant's interval;
    - ``pose beats constant``: the least-noisy true-pose control's interval lies below the constant's;
    - ``pose degrades with σ``: true-pose errors increase with σ.

    A failed check means the probe (not the encoder) is at fault. Missing controls give no row.
    """
    from spa_lite.probe.controls import parse_control

    ctrl = {parse_control(r["params"]["control"]): r for r in results if r.get("params", {}).get("control")}
    const = next((r for c, r in ctrl.items() if c.kind == "constant"), None)
    base = (const or (results[0] if results else None))
    noise = next((r for c, r in ctrl.items() if c.kind == "noise"), None)
    poses = [r for c, r in sorted(ctrl.items(), key=lambda cr: cr[0].sigma) if c.kind == "pose"]
    rows = []
    for m in metrics:
        if base is None:
            break
        ci = base["mean_predictor_interval"][m]
        if noise is not None:
            e = noise["interval"][m]["estimate"]
            rows.append({"check": "noise ≈ constant", "metric": m, "passed": bool(ci["lo"] <= e <= ci["hi"]),
                         "detail": f"noise {e:.4g} vs constant [{ci['lo']:.4g}, {ci['hi']:.4g}]"})
        if poses:
            hi = poses[0]["interval"][m]["hi"]
            rows.append({"check": "pose beats constant", "metric": m, "passed": bool(hi < ci["lo"]),
                         "detail": f"{result_label(poses[0])} ≤ {hi:.4g} < constant ≥ {ci['lo']:.4g}"})
        if len(poses) > 1:
            e = [r["interval"][m]["estimate"] for r in poses]
            rows.append({"check": "pose degrades with σ", "metric": m, "passed": bool(np.all(np.diff(e) > 0)),
                         "detail": " < ".join(f"{x:.4g}" for x in e)})
    return pd.DataFrame(rows, columns=["check", "metric", "passed", "detail"])


def fit_of(result: dict) -> str:
    """``"ok"``, ``"failed"`` or ``"n/a"`` (the constant; results written before the check: ``"unchecked"``)."""
    f = result.get("fit")
    return f.get("fit", "unchecked") if isinstance(f, dict) else "unchecked"


def fits_of(out: str | os.PathLike) -> dict[str, str]:
    """Row label → fit status of every result under a probe output folder."""

    return {result_label(r): fit_of(r) for r in read_results(out)}


def _as_pairs(pairs) -> dict[str, pd.DataFrame]:
    if isinstance(pairs, (str, os.PathLike)):

        return read_pairs(pairs)
    if not isinstance(pairs, dict) or not pairs:
        raise ValueError(f"pairs={type(pairs).__name__} must be a probe output folder or a non-empty dict "
                         f"{{label: pairs.csv frame}}")
    return pairs


def paired_differences(pairs, against: Sequence[str] | None = None,
                       metrics: Sequence[str] = ("translation_error", "rotation_error_deg"),
                       n_boot: int = 2000, level: float = 0.95, seed: int = 0,
                       fits: dict[str, str] | None = None) -> pd.DataFrame:
    """Paired differences ``a − b`` of mean held-out error, bootstrapped over held-out scenes.

    pairs: a probe output folder or ``{label: pairs frame}`` (:func:`spa_lite.probe.run.read_pairs`);
    every row must be scored on the same held-out pairs (else ``ValueError``). ``against``: labels to
    compare every other row with (e.g. ``["best constant", "raw pixels 8×8"]``); None compares all
    pairs of rows. ``fits``: label → fit status (read from the folder when ``pairs`` is one); a row
    whose fit ``"failed"`` gets no verdict (``verdict`` says why) and takes no part in the correction.
    Returns a, b, metric, difference, lo, hi, n_scenes, verdict (lower error is better), p_value,
    p_holm, holm_m and ``holm`` (the verdict after Holm's correction over every comparison of the table).
    """
    if fits is None and isinstance(pairs, (str, os.PathLike)):
        fits = fits_of(pairs)
    fits = fits or {}
    frames = _as_pairs(pairs)
    bad = [m for m in metrics if m not in METRICS or m == "translation_error_m"]
    if bad:
        raise ValueError(f"metrics={list(metrics)!r}: {bad} not allowed; choose from "
                         f"{[m for m in METRICS if m != 'translation_error_m']}")
    means = {k: pair_means(v) for k, v in frames.items()}
    labels = list(means)
    ref_index = means[labels[0]].index
    for k in labels[1:]:
        if not means[k].index.equals(ref_index):
            raise ValueError(f"rows {labels[0]!r} and {k!r} were scored on different held-out pairs "
                             f"({len(ref_index)} vs {len(means[k].index)}); a paired difference needs the same data")
    if against is None:
        todo = [(a, b) for i, a in enumerate(labels) for b in labels[i + 1:]]
    else:
        missing = [a for a in against if a not in means]
        if missing:
            raise ValueError(f"against={list(against)!r}: {missing} not among the rows {labels}")
        todo = []
        for b in against:
            todo += [(a, b) for a in labels if a != b and (b, a) not in todo]
    groups = ref_index.get_level_values("scene_id").to_numpy()
    rows = []
    for a, b in todo:
        for m in metrics:
            d = paired_difference(means[a][m].to_numpy(), means[b][m].to_numpy(), groups=groups,
                                  n_boot=n_boot, level=level, seed=seed)
            failed = [k for k in (a, b) if fits.get(k) == "failed"]
            if failed:
                v = (f"skipped: {' and '.join(map(repr, failed))} did not fit its training pairs (train error above "
                     f"90 % of the best constant's); no verdict")
                p = None
            else:
                v, p = verdict(d, a, b, lower_is_better=True), d.p_value
            rows.append({"a": a, "b": b, "metric": m, "difference": d.estimate, "lo": d.lo, "hi": d.hi,
                         "n_scenes": d.n_units, "verdict": v, "p_value": p})
    add_holm(rows)
    for r in rows:
        if r["p_holm"] is None:
            r["holm"] = "skipped (failed fit)"
        else:
            r["holm"] = (f"resolved after Holm over {r['holm_m']} (p_holm={r['p_holm']:.3g})" if r["resolved_holm"]
                         else f"not resolved after Holm over {r['holm_m']} (p_holm={r['p_holm']:.3g})")
    return pd.DataFrame(rows)


# ----------------------------------------------------------------------------- reading a probe folder
def _result_dirs(out: str | os.PathLike) -> list[Path]:
    out = Path(out)
    if (out / "result.json").is_file():
        return [out]
    dirs = sorted(p.parent for p in out.glob("*/result.json"))
    if not dirs:
        raise ValueError(f"out={str(out)!r} holds no probe result (result.json or <encoder>/result.json)")
    return dirs


def read_results(out: str | os.PathLike) -> list[dict]:
    """The ``result.json`` dicts under a probe output folder (one encoder or several)."""
    return [read_json(d / "result.json") for d in _result_dirs(out)]


def read_pairs(out: str | os.PathLike, results: Sequence[dict] | None = None) -> dict[str, pd.DataFrame]:
    """Row label (:func:`spa_lite.probe.tables.result_label`) → its per-pair frame (``pairs.csv``).

    ``results``: keep only these rows (e.g. what :func:`run_probes` just returned, when ``out``
    also holds older runs); each must be found.
    """
    found = {}
    for d in _result_dirs(out):
        found[result_label(read_json(d / "result.json"))] = pd.read_csv(d / "pairs.csv", dtype={"scene_id": str})
    if results is None:
        return found
    want = [result_label(r) for r in results]
    missing = [w for w in want if w not in found]
    if missing:
        raise ValueError(f"results name rows {missing} that out={str(out)!r} does not hold; allowed: {sorted(found)}")
    return {w: found[w] for w in want}


__all__ = ["METRICS", "display_name", "result_label", "read_results", "read_pairs", "pair_means", "pair_intervals", "summary_frame",
           "format_table", "probe_table", "control_checks", "paired_differences", "fit_of", "fits_of"]
