"""The paper's ablations at lite scale (tab:mr_loss, tab:dataset-ablation) on equal budgets.

Three ablations, each a list of :class:`Point` s (rows of the paper's tables) plus the MAE and
random-init baselines on the same budget:

- ``mask_ratio``: SPA with colour + depth + semantic losses at mask ratio 0, .25, .5, .75, .95
  (tab:mr_loss, rows 1–5), pre-trained on ``rooms`` (the paper tunes on ScanNet).
- ``loss``: mask ratio 0.5 with all three losses, then each one switched off (tab:mr_loss rows 3, 6–8);
  "semantic" is the offline class-embedding teacher, not RADIO.
- ``dataset``: single families and pairs (tab:dataset-ablation; semantic rendering off, as in the
  paper). ``rooms+tabletop-low`` pairs rooms with a *single-lab* tabletop set (``diversity="low"``,
  routed to the tabletop family inside the mix) — our analogue of Hypersim + RH20T.

Equal budgets: every point of an ablation has the same encoder preset, steps, batch, lr, seed,
views, size and total number of scenes; only the varied setting differs (:func:`plan` resolves
the configs; the tests compare them). A point = pre-train (resumable run folder) → zero-shot
camera-pose probe on one fixed ``objects`` dataset (``probe_seeds`` seeds), or (``instrument="dense"``)
the dense normal and depth probes (DPT heads; :mod:`spa_lite.probe.dense`) on held-out scenes of every
family, beside the constant control and the positive controls and paired against the random-init point
(Holm over the ablation) → optionally held-out rendering scores on the point's own val scenes and a short
Meta-World BC evaluation.

Run folders live in ``runs_dir`` named by a hash of their resolved configuration, so the same
configuration (``mr0.50-CDS`` of ``mask_ratio`` and ``loss``; the baselines) is trained once and
shared. Each finished point is ``<out_dir>/points/<point>.json`` (atomic; a rerun with the same
parameters skips it); ``<out_dir>/ablation_<name>.csv`` holds one row per point.
"""
from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from spa_lite.utils.progress import progress as tqdm

from spa_lite import pretrain
from spa_lite.configs import make_config, to_dict
from spa_lite.probe.run import slug
from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_csv, atomic_write_json, read_json
from spa_lite.utils.hashing import json_digest
from spa_lite.utils.validate import check_choice, check_range

BASE_MIX = "rooms:1.0"  # tab:mr_loss pre-trains on ScanNet; rooms is our room-scale analogue
LOSS_TERMS = ("color", "depth", "semantic", "eikonal", "sdf", "free", "mae")
PAPER_TABLE = {"mask_ratio": "mr_loss", "loss": "mr_loss", "dataset": "dataset_ablation"}
INSTRUMENTS = ("pose", "dense")
# the dense instrument's readouts: (task, head), each scored by its primary metric (lower is better)
DENSE_READOUTS = (("normals", "dpt"), ("depth", "dpt"))
DENSE_SEED_OFFSET = 7  # the dense probe's scenes use seed + 7: no point pre-trains on them
DENSE_POSITIVE = ("zoo:sup-depth-2k",)  # the instrument's positive control (a calibrator, never a competitor)


@dataclass(frozen=True)
class Point:
    """One row of an ablation: what is pre-trained, on which data."""

    name: str  # row label (the paper's method name where the row mirrors one)
    method: str = "spa"  # "spa" | "mae" | "random"
    mix: str = BASE_MIX  # pre-training dataset mix ("family:share,...")
    model: tuple = ()  # model config overrides as (field, value) pairs
    data_options: tuple = ()  # family options inside the mix, e.g. (("diversity", "low"),)
    paper_row: str | None = None  # the paper table's method for this row (None: no counterpart)

    def settings(self) -> dict[str, Any]:
        """The varied settings as CSV columns (SPA defaults filled in for the loss switches)."""
        m = dict(self.model)
        spa = self.method == "spa"
        return {"method": self.method, "mix": self.mix if self.method != "random" else "", "data_options": json.dumps(dict(self.data_options)),
                "mask_ratio": m.get("mask_ratio", 0.5) if self.method in ("spa", "mae") else np.nan,
                **{f"{k}_loss": bool(m.get(f"{k}_loss", True)) if spa else False
                   for k in ("color", "depth", "semantic")}}


def _spa(name: str, mask_ratio: float = 0.5, color=True, depth=True, semantic=True, **kw) -> Point:
    model = (("mask_ratio", mask_ratio), ("color_loss", color), ("depth_loss", depth), ("semantic_loss", semantic))
    return Point(name=name, model=model, **kw)


_NO_SEM = dict(semantic=False)  # tab:dataset-ablation: "For simplicity, semantic rendering is disabled"
ABLATIONS: dict[str, tuple[Point, ...]] = {
    "mask_ratio": tuple(_spa(f"mr{r:.2f}-CDS", r, paper_row=f"mr{r:.2f}-CDS") for r in (0.0, 0.25, 0.5, 0.75, 0.95)),
    "loss": (_spa("mr0.50-CDS", paper_row="mr0.50-CDS"), _spa("mr0.50-CS", depth=False, paper_row="mr0.50-CS"),
             _spa("mr0.50-DS", color=False, paper_row="mr0.50-DS"),
             _spa("mr0.50-CD", semantic=False, paper_row="mr0.50-CD")),
    "dataset": (_spa("rooms", **_NO_SEM, paper_row="Hypersim"),  # synthetic indoor rooms
                _spa("tabletop", **_NO_SEM, mix="tabletop:1.0", paper_row="Droid"),  # many robot labs
                _spa("objects", **_NO_SEM, mix="objects:1.0"),
                _spa("rooms+objects", **_NO_SEM, mix="rooms:0.5,objects:0.5", paper_row="Hypersim + ADT"),
                _spa("rooms+tabletop", **_NO_SEM, mix="rooms:0.5,tabletop:0.5"),
                _spa("rooms+tabletop-low", **_NO_SEM, mix="rooms:0.5,tabletop:0.5",
                     data_options=(("diversity", "low"),), paper_row="Hypersim + RH20T")),
}
BASELINES = (Point("MAE", method="mae"), Point("random", method="random"))
# the instrument's positive control trained *inside* the ablation: the same data, steps, batch and optimiser as
# every point, on ground-truth depth the methods never see (a calibrator, never a competitor; ``controls=True``)
CONTROLS = (Point("sup-depth", method="sup", model=(("model.target", "depth"),)),)


def points_of(name: str, points: list[str] | None = None, baselines: bool = True,
              mixes: dict[str, str] | None = None, controls: bool = False) -> list[Point]:
    """The points of ablation ``name`` (restricted to ``points`` if given) plus the baselines. ``mixes``
    (``dataset`` only): more rows, name → mix, e.g. ``{"rooms+scannet": "rooms:0.5,scannet:/data/scans:0.5"}``
    (a real folder is a family: :mod:`spa_lite.data.folders`), pre-trained as the other dataset rows."""
    check_choice("ablation", name, sorted(ABLATIONS))
    extra = []
    if mixes:
        if name != "dataset" or not isinstance(mixes, dict):
            raise ValueError(f"mixes={mixes!r} adds rows to ablation='dataset' (a dict name -> mix); got "
                             f"ablation={name!r}")
        taken = {p.name for p in ABLATIONS[name]} | {b.name for b in BASELINES}
        for label, mix in mixes.items():
            if not isinstance(label, str) or not label or label in taken or not isinstance(mix, str):
                raise ValueError(f"mixes: {label!r} -> {mix!r}; allowed: a new row name (not {sorted(taken)}) -> a mix "
                                 f"string 'family:share,...'")
            extra.append(_spa(label, **_NO_SEM, mix=mix))
    if not isinstance(controls, bool):
        raise ValueError(f"controls={controls!r} must be a bool (True adds {[c.name for c in CONTROLS]})")
    more = (list(BASELINES) if baselines else []) + (list(CONTROLS) if controls else [])
    allowed = [p.name for p in (*ABLATIONS[name], *extra, *more)]
    pts = list(ABLATIONS[name]) + extra + more
    if points:
        unknown = [p for p in points if p not in allowed]
        if unknown:
            raise ValueError(f"points={list(points)} names {unknown}, not points of ablation {name!r}; "
                             f"allowed: {allowed}")
        pts = [p for p in pts if p.name in points]
    return pts


def _hash(obj: Any) -> str:
    return json_digest(obj, "sha1", 10)


def plan(name: str, steps: int, scenes: int, views: int, size: int, seed: int = 0, batch_size: int = 1,
         lr: float = 1e-3, preset: str = "tiny", points: list[str] | None = None, baselines: bool = True,
         mixes: dict[str, str] | None = None, controls: bool = False) -> list[dict]:
    """Validate everything and resolve every point: data parameters, configs, run-folder key (no work done)."""
    from spa_lite.data import resolve_params

    check_range("steps", steps, 1, integer=True)
    check_range("scenes", scenes, 1, integer=True)
    check_range("batch_size", batch_size, 1, integer=True)
    out = []
    for p in points_of(name, points, baselines, mixes, controls):
        data = None if p.method == "random" else dict(mix=p.mix, scenes=scenes, views=views, size=size, seed=seed,
                                                     **dict(p.data_options))
        if data is not None:
            resolve_params(**data)  # raises ValueError for sizes/views/scenes the data API refuses
        over = {**(dict(p.model) if p.method in ("spa", "sup") else {}), "batch_size": batch_size, "lr": lr}
        tree = make_config(p.method, preset, {"steps": steps, "seed": seed, **over})
        cfgs = {"encoder": tree.encoder, "model": tree.model, "train": tree.train}
        key = {"method": p.method, "preset": preset, "data": data,
               "configs": {k: v for k, v in to_dict(tree).items() if k != "method"}}
        out.append({"point": p, "data": data, "overrides": over, "configs": cfgs, "key": _hash(key)})
    return out


def _final(metrics: pd.DataFrame, col: str) -> float:
    """Mean of the last 10 % (at least one) logged rows — less noisy than the last step alone."""
    if col not in metrics or metrics.empty:
        return float("nan")
    tail = metrics[col].tail(max(1, len(metrics) // 10))
    return float(tail.mean())


def _heldout(run_dir: Path, data_path: Path, samples: int, seed: int) -> dict:
    """Held-out rendering scores on the point's own val scenes (cached in the run folder)."""
    from spa_lite.data import load_dataset
    from spa_lite.train.report import evaluate_heldout, load_run_model

    cache = run_dir / f"heldout_{samples}.json"
    step = int(pd.read_csv(run_dir / "metrics.csv")["step"].max())
    if cache.is_file() and read_json(cache).get("step") == step:
        return read_json(cache)["result"]
    try:
        val = load_dataset(data_path, split="val")
    except ValueError:  # no family has a second scene to hold out
        val = None
    res = {} if val is None else evaluate_heldout(load_run_model(run_dir)[0], val, max_samples=samples, seed=seed)
    atomic_write_json(cache, {"step": step, "samples": samples, "result": res})
    return res


def check_args(name: str, steps: int, scenes: int, views: int, size: int, *, probe_epochs: int = 5,
               probe_seeds: int = 3, seed: int = 0, embodied: bool = False, points: list[str] | None = None,
               baselines: bool = True, batch_size: int = 1, lr: float = 1e-3, preset: str = "tiny",
               probe_scenes: int = 12, probe_views: int | None = None, heldout_samples: int = 0,
               embodied_options: dict | None = None, probe_protocol: str = "controlled",
               mixes: dict[str, str] | None = None, instrument: str = "pose", dense_options: dict | None = None,
               positive_controls: tuple | list = DENSE_POSITIVE, n_boot: int = 2000, controls: bool = False):
    """Every check :func:`run_ablation` makes before any work (the one validator of the CLI, notebook 06 and
    the sweep): returns the plan, the embodied options, the dense probe's config and the probe views."""
    from spa_lite.probe.protocol import get_protocol

    get_protocol(probe_protocol)  # validates the name
    check_range("views", views, 2, integer=True)
    check_range("probe_epochs", probe_epochs, 1, integer=True)
    check_range("probe_seeds", probe_seeds, 1, integer=True)
    check_range("probe_scenes", probe_scenes, 2, integer=True)
    check_range("heldout_samples", heldout_samples, 0, integer=True)
    check_range("seed", seed, 0, integer=True)
    probe_views = views if probe_views is None else probe_views
    check_range("probe_views", probe_views, 2, integer=True)
    check_choice("instrument", instrument, INSTRUMENTS)
    check_range("n_boot", n_boot, 100, integer=True)
    dense_cfg = _dense_config(dense_options) if instrument == "dense" else None
    if instrument == "dense" and (not isinstance(positive_controls, (list, tuple)) or not all(
            (isinstance(c, str) and c) or hasattr(c, "forward_features") for c in positive_controls)):
        raise ValueError(f"positive_controls={positive_controls!r} must be a list of encoder specs "
                         f"(e.g. {list(DENSE_POSITIVE)}) or encoder modules")
    if not isinstance(embodied, bool):
        raise ValueError(f"embodied={embodied!r} must be a bool (True or False)")
    plans = plan(name, steps, scenes, views, size, seed, batch_size, lr, preset, points, baselines, mixes, controls)
    emb_cfg = None
    if embodied:
        from spa_lite.embodied import EmbodiedConfig

        allowed = sorted(f.name for f in dataclasses.fields(EmbodiedConfig) if f.name not in ("encoder", "method"))
        bad = sorted(set(embodied_options or {}) - set(allowed))
        if bad:
            raise ValueError(f"embodied_options={embodied_options!r} has keys {bad}; allowed: {allowed} "
                             f"(encoder and method are set per point)")
        opts = {"tasks": ["button-press-topdown"], "demos": 5, "episodes": 5, "seeds": [100], "epochs": 20,
                **(embodied_options or {})}
        EmbodiedConfig(**opts)  # validates the options before any training
        emb_cfg = opts
    return plans, emb_cfg, dense_cfg, probe_views


def run_ablation(name: str, out_dir: str | Path, steps: int = 8, scenes: int = 4, views: int = 3, size: int = 64,
                 probe_epochs: int = 5, probe_seeds: int = 3, seed: int = 0, embodied: bool = False, *,
                 points: list[str] | None = None, baselines: bool = True, batch_size: int = 1, lr: float = 1e-3,
                 preset: str = "tiny", probe_scenes: int = 12, probe_views: int | None = None,
                 heldout_samples: int = 0, runs_dir: str | Path | None = None,
                 embodied_options: dict | None = None, probe_protocol: str = "controlled",
                 mixes: dict[str, str] | None = None, instrument: str = "pose", dense_data: Any = None,
                 dense_options: dict | None = None, positive_controls: tuple | list = DENSE_POSITIVE,
                 n_boot: int = 2000, controls: bool = False, dense_dir: str | Path | None = None,
                 progress: bool = True) -> pd.DataFrame:
    """Run (or resume) ablation ``name``; write and return ``<out_dir>/ablation_<name>.csv``'s frame.

    ``probe_protocol``: the camera-pose probe's protocol (``spa_lite.probe.protocol``: "controlled" —
    window views and early stopping — or "paper", Appendix F); it builds the probe data's views.

    ``controls``: add :data:`CONTROLS` (``sup-depth``: the dense instrument's positive control pre-trained
    on the ablation's own data at its budget) as points.

    ``instrument``: ``"pose"`` (the camera-pose probe, the default) or ``"dense"``: the normal and depth
    probes of :data:`DENSE_READOUTS` on ``dense_data`` (a dataset folder; None builds ``probe_scenes``
    scenes of the dense instrument's mix, ``spa_lite.probe.dense.INSTRUMENT_DATA``, at ``seed + 7``, which no
    point trains on), with ``dense_options``
    (:class:`~spa_lite.probe.dense.DenseProbeConfig` fields). The constant control and
    ``positive_controls`` are probed on the same images (``<out_dir>/dense_reference.csv``), and every
    point and reference is paired against the ``random`` point over held-out scenes (``n_boot``
    resamples), Holm over the ablation's comparisons (``<out_dir>/dense_differences.csv``). The probe rows live
    in ``dense_dir`` (default ``<out_dir>/dense``), one folder per (row, task, head) named for the row: ablations
    that share points (the baselines, ``mr0.50-CDS``, the control) can share it, and each row is probed once.
    """
    from spa_lite.data import build_dataset, load_dataset
    from spa_lite.probe import ProbeConfig, run_probe
    from spa_lite.probe.protocol import dataset_options

    plans, emb_cfg, dense_cfg, probe_views = check_args(
        name, steps, scenes, views, size, probe_epochs=probe_epochs, probe_seeds=probe_seeds, seed=seed,
        embodied=embodied, points=points, baselines=baselines, batch_size=batch_size, lr=lr, preset=preset,
        probe_scenes=probe_scenes, probe_views=probe_views, heldout_samples=heldout_samples,
        embodied_options=embodied_options, probe_protocol=probe_protocol, mixes=mixes, instrument=instrument,
        dense_options=dense_options, positive_controls=positive_controls, n_boot=n_boot, controls=controls)
    out = Path(out_dir)
    runs = Path(runs_dir) if runs_dir is not None else out / "runs"
    params = dict(name=name, steps=steps, scenes=scenes, views=views, size=size, probe_epochs=probe_epochs,
                  probe_seeds=probe_seeds, seed=seed, embodied=embodied, embodied_options=emb_cfg,
                  batch_size=batch_size, lr=lr, preset=preset, probe_scenes=probe_scenes, probe_views=probe_views,
                  heldout_samples=heldout_samples, probe_protocol=probe_protocol)
    dense_root = Path(dense_dir) if dense_dir is not None else out / "dense"
    if instrument == "dense":  # enters a point's identity only when set: pose points keep their records
        from spa_lite.probe.dense import INSTRUMENT_DATA
        from spa_lite.probe.run import load_splits

        dense_path = (build_dataset(mix=INSTRUMENT_DATA["mix"], scenes=probe_scenes, views=probe_views, size=size,
                                    seed=seed + DENSE_SEED_OFFSET, progress=False) if dense_data is None
                      else dense_data)
        splits = load_splits(dense_path)  # opened and fingerprinted once, for every row of the ablation
        params.update(instrument="dense", dense_data=splits[2], dense_options=dense_cfg.to_dict(),
                      positive_controls=[_label(c) for c in positive_controls], n_boot=n_boot)
    atomic_write_json(out / "params.json", {**params, "points": [p["point"].name for p in plans],
                                            "runs_dir": str(runs)})
    atomic_write_json(out / "environment.json", environment_info())
    probe_data = (build_dataset(family="objects", scenes=probe_scenes, views=probe_views, size=size, seed=seed,
                                progress=False, **dataset_options(probe_protocol)) if instrument == "pose" else None)
    rows = []
    bar = tqdm(plans, desc=f"ablation {name}", unit="point", disable=not progress)
    for pl in bar:
        p: Point = pl["point"]
        bar.set_postfix(point=p.name)
        ppath = out / "points" / f"{slug(p.name)}.json"
        point_params = {**params, "point": p.name, "key": pl["key"]}
        if ppath.is_file() and read_json(ppath).get("params") == point_params:
            rows.append(read_json(ppath)["row"])
            continue
        t0 = time.time()
        run_dir, data_path = pretrain_point(pl, runs, preset, progress)
        train_scenes = (0 if data_path is None else
                        len({s["scene_id"] for s in load_dataset(data_path, split="train").samples}))
        metrics = pd.read_csv(run_dir / "metrics.csv")
        if instrument == "pose":
            probe = run_probe(str(run_dir), probe_data,
                              run_dir / f"probe_{_hash([str(probe_data), probe_epochs, seed, probe_protocol])}",
                              seeds=probe_seeds, seed=seed, cfg=ProbeConfig(epochs=probe_epochs),
                              progress=progress, name=p.name, protocol=probe_protocol)
            pose = _pose_columns(probe, probe_protocol)
        else:
            pose = _pose_columns(None, probe_protocol)
            pose.update(_dense_columns(_dense_results(str(run_dir), p.name, splits, dense_root, dense_cfg, seed,
                                                      n_boot, progress)))
        held = {}
        if heldout_samples and p.method != "random":
            held = _heldout(run_dir, data_path, heldout_samples, seed)
        success = float("nan")
        if emb_cfg is not None:
            from spa_lite.embodied import EmbodiedConfig, run_embodied

            cfg = EmbodiedConfig(encoder=str(run_dir), method=p.name, **emb_cfg)
            edf = run_embodied(cfg, run_dir / f"embodied_{_hash(emb_cfg)}", progress=progress)
            success = float(edf["value"].mean())
        row = {"ablation": name, "point": p.name, **p.settings(), "preset": preset, "steps": steps,
               "batch_size": batch_size, "scenes": scenes if data_path else 0,
               "train_scenes": train_scenes, "seed": seed, "paper_row": p.paper_row, **pose,
               "pretrain_loss": _final(metrics, "loss"),
               **{f"pretrain_loss_{t}": _final(metrics, f"loss/{t}") for t in LOSS_TERMS},
               "pretrain_psnr": _final(metrics, "metric/psnr"),
               "heldout_psnr": held.get("psnr", float("nan")),
               "heldout_baseline_psnr": held.get("baseline_psnr", float("nan")),
               "heldout_depth_abs_rel": held.get("depth_abs_rel", float("nan")),
               "embodied_success": success, "run_dir": str(run_dir), "wall_s": round(time.time() - t0, 1)}
        atomic_write_json(ppath, {"params": point_params, "row": row, "environment": environment_info()})
        rows.append(row)
    df = pd.DataFrame(rows)
    if instrument == "dense":
        refs = [_dense_results(r, _label(r), splits, dense_root, dense_cfg, seed, n_boot, progress)
                for r in ("control:constant", *positive_controls)]
        atomic_write_csv(out / "dense_reference.csv", pd.DataFrame([{"row": r[0]["row"], **_dense_columns(r)}
                                                                    for r in refs]))
        df = _attach_dense_differences(df, out, dense_root, refs, n_boot)
    df = attach_paper(df, name)
    atomic_write_csv(out / f"ablation_{name}.csv", df)
    return df


def pretrain_point(pl: dict, runs_dir: str | Path, preset: str = "tiny", progress: bool = True) -> tuple[Path, Path | None]:
    """Pre-train (or resume) one point of :func:`plan` into its run folder ``<runs_dir>/<method>_<key>`` (the
    folder every ablation sharing the configuration uses); returns (run folder, its dataset folder or None)."""
    from spa_lite.data import build_dataset

    p, train = pl["point"], pl["configs"]["train"]
    run_dir = Path(runs_dir) / f"{p.method}_{pl['key']}"
    data_path = build_dataset(**pl["data"], progress=False) if pl["data"] is not None else None
    pretrain.run(method=p.method, preset=preset, data=data_path, out=run_dir, steps=train.steps, seed=train.seed,
                 progress=progress, **pl["overrides"])
    return run_dir, data_path


def _pose_columns(probe: dict | None, protocol: str) -> dict:
    """The pose probe's columns of a row (NaN throughout when the point was not pose-probed)."""
    nan = float("nan")
    if probe is None:
        keys = ("trans_err_mean", "trans_err_std", "rot_err_deg_mean", "rot_err_deg_std", "rot_err_rad_mean",
                "rot_err_rad_std", "trans_err_lo", "trans_err_hi", "rot_err_deg_lo", "rot_err_deg_hi",
                "mean_predictor_trans", "mean_predictor_rot_deg")
        return {**{k: nan for k in keys}, "probe_seeds": 0, "probe_protocol": protocol}
    te, rd, rr = probe["translation_error"], probe["rotation_error_deg"], probe["rotation_error_rad"]
    return {"trans_err_mean": te["mean"], "trans_err_std": te["std"],
            "rot_err_deg_mean": rd["mean"], "rot_err_deg_std": rd["std"],
            "rot_err_rad_mean": rr["mean"], "rot_err_rad_std": rr["std"],
            "probe_seeds": len(te["per_seed"]),
            **{f"{k}_{end}": probe.get("interval", {}).get(m, {}).get(end, nan)
               for k, m in (("trans_err", "translation_error"), ("rot_err_deg", "rotation_error_deg"))
               for end in ("lo", "hi")},  # 95 % over held-out scenes
            "probe_protocol": protocol,
            "mean_predictor_trans": probe["mean_predictor"]["translation_error"],
            "mean_predictor_rot_deg": probe["mean_predictor"]["rotation_error_deg"]}


def _label(encoder) -> str:
    return encoder if isinstance(encoder, str) else type(encoder).__name__


def _dense_config(options: dict | None):
    from spa_lite.probe.dense import DenseProbeConfig

    if options is not None and not isinstance(options, dict):
        raise ValueError(f"dense_options={options!r} must be a dict of DenseProbeConfig fields")
    try:
        return DenseProbeConfig(**(options or {}))
    except TypeError as e:
        allowed = [f.name for f in dataclasses.fields(DenseProbeConfig)]
        raise ValueError(f"dense_options={options!r}: {e}; allowed keys: {allowed}") from None


def _dense_results(encoder, label: str, splits: tuple, dense_root: Path, cfg, seed: int, n_boot: int,
                   progress: bool) -> list[dict]:
    """One row of the dense instrument: every readout of :data:`DENSE_READOUTS` (one feature extraction), on
    ``splits`` (:func:`spa_lite.probe.run.load_splits` of the probe set, made once per ablation)."""
    from spa_lite.probe.dense import run_dense_probe

    shared: dict = {"splits": splits}
    return [run_dense_probe(encoder, splits[:2], dense_root / f"{slug(label)}__{task}__{head}", task=task, head=head,
                            cfg=cfg, seed=seed, name=label, n_boot=n_boot, progress=progress, shared=shared)
            for task, head in DENSE_READOUTS]


def _dense_columns(results: list[dict]) -> dict:
    """``<task>_<metric>`` (the primary metric's held-out estimate), its ``_lo`` / ``_hi`` and ``<task>_fit``."""
    from spa_lite.probe.dense import PRIMARY

    cols = {}
    for r in results:
        m = PRIMARY[r["task"]]
        iv = r["interval"][m]
        cols.update({f"{r['task']}_{m}": iv["estimate"], f"{r['task']}_{m}_lo": iv["lo"],
                     f"{r['task']}_{m}_hi": iv["hi"], f"{r['task']}_fit": r["fit"]["fit"]})
    return cols


def _attach_dense_differences(df: pd.DataFrame, out: Path, dense_root: Path, refs: list[list[dict]],
                              n_boot: int) -> pd.DataFrame:
    """Each point − the ``random`` point on the dense readouts (paired over held-out scenes, Holm over every
    comparison of the ablation, references included): ``<task>_vs_random`` (positive: the point errs less),
    ``_lo``, ``_hi``, ``_p_holm``, ``_resolved`` (Holm's verdict, :func:`spa_lite.stats.add_holm`) and ``_verdict``. Written to ``<out>/dense_differences.csv``; every pair of the
    ablation's points, in a Holm family of its own, to ``<out>/dense_pairwise.csv``."""
    from spa_lite.probe.dense import PRIMARY, dense_differences
    from spa_lite.utils.io import read_json

    df = df.copy()
    if "random" not in set(df["point"]):
        for task, _ in DENSE_READOUTS:
            df[f"{task}_vs_random"] = float("nan")
        return df
    results = [read_json(dense_root / f"{slug(p)}__{t}__{h}" / "result.json")
               for p in df["point"] for t, h in DENSE_READOUTS] + [r for ref in refs for r in ref]
    diffs = dense_differences(dense_root, results, against=["random"], n_boot=n_boot)
    atomic_write_csv(out / "dense_differences.csv", diffs)
    # the ablation's own question: do its points differ from one another? Every pair of points (references left
    # out), its own Holm family
    own = results[:len(df) * len(DENSE_READOUTS)]
    atomic_write_csv(out / "dense_pairwise.csv", dense_differences(dense_root, own, n_boot=n_boot))
    for task, _ in DENSE_READOUTS:
        m = PRIMARY[task]
        vals = {}
        for _, d in diffs[(diffs["task"] == task) & (diffs["metric"] == m)].iterrows():
            other, sign = (d["a"], -1.0) if d["b"] == "random" else (d["b"], 1.0)  # report random − point
            lo, hi = sorted((sign * d["lo"], sign * d["hi"]))
            vals[other] = (sign * d["difference"], lo, hi, d["p_holm"], d["resolved_holm"] == True, d["verdict"])  # noqa: E712
        empty = (0.0, 0.0, 0.0, None, False, "the baseline itself")
        for i, key in enumerate(("", "_lo", "_hi", "_p_holm", "_resolved", "_verdict")):
            df[f"{task}_vs_random{key}"] = [vals.get(p, empty)[i] for p in df["point"]]
    return df


def attach_paper(df: pd.DataFrame, name: str) -> pd.DataFrame:
    """Add ``paper_mean_sr``: the paper's VC-1 Mean S.R. (%) of each row's counterpart (NaN if none)."""
    from spa_lite.paper.tables import load_table

    t = load_table(PAPER_TABLE[name])
    sr = t[t["suite"] == "Mean S.R."].set_index("method")["value"]
    return df.assign(paper_mean_sr=[float(sr[r]) if isinstance(r, str) and r in sr.index else float("nan")
                                    for r in df["paper_row"]])


_OURS = {"trans": ("trans_err", 1e2, "ours: pose trans. err (×1e-2, norm.)"),
         "rot": ("rot_err_deg", 1.0, "ours: pose rot. err (deg)")}
PAPER_COL = "paper: VC-1 Mean S.R. (%)"


def paper_table(df: pd.DataFrame, name: str, digits: int = 2) -> pd.DataFrame:
    """The ablation in the shape of the paper's table: its settings, the paper's VC-1 Mean S.R. for the row
    (what the paper measured, success %), then our pose-probe errors (what we measured) — never one column."""
    check_choice("ablation", name, sorted(ABLATIONS))
    mark = {True: "✓", False: "✗"}
    out = pd.DataFrame(index=pd.Index(df["point"], name="point"))
    if name == "dataset":
        out["Datasets"] = [f"{m} {o}" if o not in ("{}", "") else m for m, o in zip(df["mix"], df["data_options"])]
    else:
        out["Mask Ratio"] = [f"{r:.2f}" if r == r else "—" for r in df["mask_ratio"]]
        for c in ("color", "depth", "semantic"):
            out[f"{c[0].upper()}."] = [mark[bool(v)] if m == "spa" else "—" for v, m in zip(df[f"{c}_loss"], df["method"])]
    out[PAPER_COL] = [f"{v:.2f}" if v == v else "—" for v in df["paper_mean_sr"]]
    if df["trans_err_mean"].notna().any():
        for col, k, label in _OURS.values():
            out[label] = [f"{m * k:.{digits}f}±{s * k:.{digits}f}" for m, s in zip(df[f"{col}_mean"], df[f"{col}_std"])]
    for task, metric, label, _ in _DENSE_LABELS:
        col = f"{task}_{metric}"
        if col in df and df[col].notna().any():
            out[f"ours: {label}"] = [f"{v:.{digits + 1}f} [{lo:.{digits + 1}f}, {hi:.{digits + 1}f}]"
                                     for v, lo, hi in zip(df[col], df[f"{col}_lo"], df[f"{col}_hi"])]
            if f"{task}_vs_random" in df and df[f"{task}_vs_random"].notna().any():
                out[f"ours: {task} better than random by (Holm p)"] = [
                    "—" if pt == "random" else f"{v:+.{digits + 1}f} [{lo:+.{digits + 1}f}, {hi:+.{digits + 1}f}] "
                    f"(p={ph:.3f})" if ph is not None and ph == ph else f"{v:+.{digits + 1}f} (no verdict)"
                    for pt, v, lo, hi, ph in zip(df["point"], df[f"{task}_vs_random"], df[f"{task}_vs_random_lo"],
                                                 df[f"{task}_vs_random_hi"], df[f"{task}_vs_random_p_holm"])]
    if df["heldout_psnr"].notna().any():
        out["ours: held-out PSNR (dB)"] = [f"{v:.2f}" if v == v else "—" for v in df["heldout_psnr"]]
    if df["embodied_success"].notna().any():
        out["ours: Meta-World BC S.R. (%)"] = [f"{v:.1f}" if v == v else "—" for v in df["embodied_success"]]
    return out


_DENSE_LABELS = (("normals", "angle_deg", "normal angle error [deg]", "normals, DPT probe"),
                 ("depth", "abs_rel", "depth AbsRel [-] (scale-inv.)", "depth, DPT probe"))


def read_reference(out_dir: str | Path) -> pd.DataFrame | None:
    """The dense instrument's reference rows (constant control, positive controls) of an ablation folder."""
    f = Path(out_dir) / "dense_reference.csv"
    return pd.read_csv(f) if f.is_file() else None


def plot_ablation(df: pd.DataFrame, name: str, reference: pd.DataFrame | None = None):
    """Our instrument per point beside the paper's Mean S.R.: the pose errors (mean ± std over probe seeds),
    or, for a dense-instrument run, the normal and depth errors with their 95 % intervals over held-out
    scenes, the random-init line and ``reference``'s lines (constant control, positive controls)."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    check_choice("ablation", name, sorted(ABLATIONS))
    if "normals_angle_deg" in df and df["normals_angle_deg"].notna().any():
        return _plot_dense(df, name, reference)
    base = df[df["method"] != "spa"]
    spa = df[df["method"] == "spa"]
    fig, axes = plt.subplots(1, 3, figsize=(13.5, 3.8))
    for ax, (col, k, label) in zip(axes[:2], _OURS.values()):
        unit = label.split("(")[-1].rstrip(")")
        if name == "mask_ratio":
            ax.errorbar(spa["mask_ratio"], spa[f"{col}_mean"] * k, yerr=spa[f"{col}_std"] * k, marker="o",
                        capsize=3, label="SPA (ours)")
            for (_, b), ls in zip(base.iterrows(), ("--", ":")):
                ax.axhline(b[f"{col}_mean"] * k, color="grey", ls=ls, label=f"{b['point']} (same budget)")
            ax.set_xlabel("mask ratio [-]")
        else:
            x = np.arange(len(df))
            colors = ["C0" if m == "spa" else "0.6" for m in df["method"]]
            ax.bar(x, df[f"{col}_mean"] * k, yerr=df[f"{col}_std"] * k, color=colors, capsize=3)
            ax.set_xticks(x, df["point"], rotation=35, ha="right", fontsize=8)
            top = float(np.nanmax((df[f"{col}_mean"] + df[f"{col}_std"]) * k))
            low = float(np.nanmin((df[f"{col}_mean"] - df[f"{col}_std"]) * k))
            ax.set_ylim(max(0.0, low - 0.5 * (top - low) - 0.02 * top), top + 0.3 * (top - low) + 0.01 * top)
            ax.set_xlabel("ablation point")
        ax.axhline(df[f"mean_predictor_{'trans' if col == 'trans_err' else 'rot_deg'}"].iloc[0] * k, color="k",
                   lw=0.8, ls="-.", label="mean predictor")
        ax.set_ylabel(f"pose-probe error [{unit}]" + (" (axis cut)" if name != "mask_ratio" else ""))
        ax.set_title("ours: " + label.split(": ")[1].split(" (")[0] + " (lower is better)")
        handles, _ = ax.get_legend_handles_labels()
        if name != "mask_ratio":
            handles += [Patch(color="C0", label="SPA (ours)"), Patch(color="0.6", label="baselines (same budget)")]
        ax.legend(handles=handles, fontsize=7)
    ax = axes[2]
    has = df[df["paper_mean_sr"].notna()]
    if name == "mask_ratio":
        ax.plot(has["mask_ratio"], has["paper_mean_sr"], "s-", color="C3", label="paper (ViT-B, ScanNet)")
        ax.set_xlabel("mask ratio [-]")
    else:
        ax.bar(np.arange(len(has)), has["paper_mean_sr"], color="C3", label="paper row (our analogue)")
        ax.set_xticks(np.arange(len(has)), [p if p == r else f"{p}\n≈ {r}" for p, r in zip(has["point"], has["paper_row"])],
                      rotation=35, ha="right", fontsize=7)
        ax.set_xlabel("ablation point (≈ paper row)")
        if len(has):
            ax.set_ylim(has["paper_mean_sr"].min() - 3, has["paper_mean_sr"].max() + 2)
    ax.set_ylabel("VC-1 Mean S.R. [%] (paper)")
    ax.set_title(f"paper: tab:{PAPER_TABLE[name].replace('_ablation', '-ablation')}")
    ax.legend(fontsize=7)
    fig.suptitle(f"Ablation '{name}': our pose probe (equal budgets) vs the paper's VC-1 success", fontsize=10)
    fig.tight_layout()
    return fig


def _plot_dense(df: pd.DataFrame, name: str, reference: pd.DataFrame | None):
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    fig, axes = plt.subplots(1, 3, figsize=(15.0, 5.0))
    x = np.arange(len(df))
    rand = df[df["point"] == "random"]
    handles: dict = {}
    for ax, (task, metric, label, title) in zip(axes[:2], _DENSE_LABELS):
        col = f"{task}_{metric}"
        v, lo, hi = df[col].to_numpy(float), df[f"{col}_lo"].to_numpy(float), df[f"{col}_hi"].to_numpy(float)
        roles = [("C0", "SPA points (ours)") if m == "spa" else
                 ("C2", "sup-depth: positive control (same data and budget)") if m == "sup" else
                 ("0.45", "MAE / random init (same budget)") for m in df["method"]]
        for i, (c, lab) in enumerate(roles):  # points with their intervals: an axis cut to the data, not bars
            h = ax.errorbar(x[i], v[i], yerr=[[v[i] - lo[i]], [hi[i] - v[i]]], fmt="o", color=c, capsize=4, ms=6)
            handles.setdefault(lab, h)
        if f"{task}_vs_random_resolved" in df:  # mark the points Holm separates from random init
            for i, (res, d) in enumerate(zip(df[f"{task}_vs_random_resolved"], df[f"{task}_vs_random"])):
                if res == True:  # noqa: E712 (a CSV's missing value reads as NaN, which is truthy)
                    ax.annotate("▲" if d > 0 else "▼", (i, hi[i]), xytext=(0, 3), textcoords="offset points",
                                ha="center", va="bottom", fontsize=9)
        lines = []
        if len(rand):
            lines.append((float(rand[col].iloc[0]), "0.3", "--", "random init (same budget)"))
        if reference is not None and col in reference:
            for (_, r), c in zip(reference.iterrows(), ("k", "C2", "C4", "C5")):
                lab = "constant map (control)" if r["row"] == "control:constant" else f"{r['row']} (positive control)"
                lines.append((float(r[col]), c, "-." if c == "k" else ":", lab))
        for y, c, ls, lab in lines:
            ax.axhline(y, color=c, ls=ls, lw=1.2)
            handles.setdefault(lab, Line2D([], [], color=c, ls=ls))
        ax.set_xticks(x, df["point"], rotation=35, ha="right", fontsize=8)
        ax.set_xlabel("ablation point")
        ax.set_ylabel(f"held-out {label} (axis cut)")
        ax.set_title(f"ours: {title} (lower is better; 95 % CI)", fontsize=9)
        ys = np.concatenate([lo, hi, [y for y, *_ in lines]])
        span = np.nanmax(ys) - np.nanmin(ys)
        ax.set_ylim(np.nanmin(ys) - 0.08 * span, np.nanmax(ys) + 0.12 * span)
        ax.grid(axis="y", alpha=0.3)
    ax = axes[2]
    has = df[df["paper_mean_sr"].notna()]
    ax.bar(np.arange(len(has)), has["paper_mean_sr"], color="C3", label="paper row (our analogue)")
    ax.set_xticks(np.arange(len(has)), [p if p == r else f"{p}\n≈ {r}" for p, r in zip(has["point"], has["paper_row"])],
                  rotation=35, ha="right", fontsize=7)
    if len(has):
        ax.set_ylim(has["paper_mean_sr"].min() - 3, has["paper_mean_sr"].max() + 2)
    ax.set_xlabel("ablation point (≈ paper row)")
    ax.set_ylabel("VC-1 Mean S.R. [%] (paper)")
    ax.set_title(f"paper: tab:{PAPER_TABLE[name].replace('_ablation', '-ablation')}", fontsize=9)
    ax.legend(fontsize=7)
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=3, fontsize=8, frameon=False)
    steps = sorted(set(df["steps"]))
    fig.suptitle(f"Ablation '{name}' at {steps[0] if len(steps) == 1 else steps} pre-training steps: our dense probes "
                 f"vs the paper's VC-1 success (error bars: each row's 95 % CI; ▲/▼: its paired difference from "
                 f"random init, resolved after Holm)\n"
                 f"{dense_calibration(df)}", fontsize=10)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    return fig


def dense_calibration(df: pd.DataFrame) -> str:
    """In words, per dense readout: does the in-ablation positive control (``sup`` points) beat random init
    after Holm — the instrument *sees* at this budget — or not (*blind at this budget*: no verdict)?"""
    sup = df[df["method"] == "sup"]
    if sup.empty or "normals_vs_random" not in df:
        return "no in-ablation positive control: the instrument is not calibrated at this budget"
    words = []
    for task, _ in DENSE_READOUTS:
        seen = [res == True and d > 0 for res, d in zip(sup[f"{task}_vs_random_resolved"], sup[f"{task}_vs_random"])]  # noqa: E712
        words.append(f"{task}: {'sees its positive control' if any(seen) else 'BLIND at this budget (no verdict)'}")
    return "; ".join(words)


def _patch(color: str, label: str):
    from matplotlib.patches import Patch

    return Patch(color=color, label=label)


__all__ = ["Point", "ABLATIONS", "BASELINES", "CONTROLS", "INSTRUMENTS", "DENSE_READOUTS", "DENSE_POSITIVE", "points_of", "plan",
           "run_ablation", "pretrain_point", "attach_paper", "paper_table", "plot_ablation", "read_reference", "dense_calibration", "PAPER_COL"]
