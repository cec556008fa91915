"""Held-out evaluation of pre-training runs, with the controls that say whether anything was learned.

For SPA every held-out sample is rendered (all pixels, no masking) by these *variants*, each scored
per view by PSNR (over pixels with valid depth) and depth abs-rel ``mean |d̂ − d| / d``:

- ``trained``: the run's EMA model;
- ``mean_features``: the same model with every view's feature map replaced by its spatial mean —
  the ablation that removes the image layout the method claims to use (a gain it shares is not
  the images' doing: e.g. the depth-derived scene box);
- ``untrained``: the model at step 0 (same seed, same ``init_from``), i.e. what the architecture,
  the box and the frames give without any training;
- ``per_view_mean``: the trivial baseline predicting each view's own mean colour and mean depth;
- ``*_novel`` (``novel_view=True``): the volume built from all views but the last, scored on the
  last one — novel-view synthesis, where the target view's image never enters the model.
For SPA also the mesh of the SDF's zero level set against the ground-truth depth points (Chamfer,
metres; :mod:`spa_lite.train.geometry`). For MAE the variants are ``trained``, ``untrained`` and
``per_view_mean``, scored by PSNR on the masked patches. For the supervised positive controls
(``sup``, :mod:`spa_lite.model.supervised`) the variants are ``trained`` and ``untrained``, scored by
their own objective on held-out views: ``depth`` — raw and median-scaled depth abs-rel, normal angle
(degrees); ``xyz`` — the scene-frame point error (metres) and the [CLS] camera pose's rotation (degrees,
of the projection of the predicted 3×3 onto a rotation) and centre (metres) errors; ``state`` — the
[CLS] state's mean squared error in standardised units (1 = the training mean's level).

Intervals: 95 % bootstrap over held-out *scenes* (a scene's views are resampled together); the
claims are paired differences (``trained − control`` on the same views) with a verdict
(:mod:`spa_lite.stats`). Several runs (pre-training seeds) pool their rows; each row keeps its run.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd
import torch
from torch.utils.data import DataLoader
from spa_lite.utils.progress import progress as tqdm

from spa_lite.stats import bootstrap_ci, paired_difference, verdict
from spa_lite.utils.io import atomic_write_csv, atomic_write_json, read_json
from spa_lite.utils.validate import check_range

METRICS = {"psnr": False, "depth_abs_rel": True, "chamfer_m": True, "accuracy_m": True, "completeness_m": True,
           "depth_si_abs_rel": True, "normal_angle_deg": True, "xyz_error_m": True, "pose_rotation_deg": True,
           "pose_centre_m": True, "state_mse": True}
PER_SAMPLE = ("chamfer_m", "accuracy_m", "completeness_m")  # one value per sample (geometry), not per view


def sample_indices(n_total: int, max_samples: int | None) -> list[int]:
    """All indices, or ``max_samples`` evenly spaced ones (a mix is stored family by family, so the
    first n would be one family)."""
    if max_samples is None or max_samples >= n_total:
        return list(range(n_total))
    return sorted({int(round(x)) for x in np.linspace(0, n_total - 1, max_samples)})


def _psnr(sq: torch.Tensor, n: torch.Tensor) -> np.ndarray:
    return (-10.0 * torch.log10((sq / n.clamp(min=1)).clamp(min=1e-10))).double().numpy()


def _view_rows(pred_rgb, pred_depth, rgb, depth, views) -> dict[str, np.ndarray]:
    """Per-view PSNR and abs-rel of [V, 3, H, W] / [V, H, W] renders over valid-depth pixels."""
    valid = depth > 0
    n = valid.flatten(1).sum(1)
    sq = (((pred_rgb.clamp(0, 1) - rgb) ** 2).sum(1) * valid).flatten(1).sum(1)
    rel = ((pred_depth - depth).abs() / depth.clamp(min=1e-6) * valid).flatten(1).sum(1)
    return {"view": np.asarray(views), "psnr": _psnr(sq, 3 * n),
            "depth_abs_rel": (rel / n.clamp(min=1)).double().numpy()}


def _baseline(rgb, depth):
    valid = depth > 0
    n = valid.flatten(1).sum(1).clamp(min=1)
    mean_rgb = (rgb * valid[:, None]).flatten(2).sum(-1) / n[:, None]
    mean_d = (depth * valid).flatten(1).sum(1) / n
    return mean_rgb[..., None, None].expand_as(rgb), mean_d[:, None, None].expand_as(depth)


@torch.no_grad()
def spa_records(model, dataset, variant: str, features: str = "image", novel_view: bool = False,
                geometry: bool = True, max_samples: int | None = None, chunk: int | None = None,
                progress: bool = True) -> pd.DataFrame:
    """Per-view rows of one SPA variant (plus ``per_view_mean`` rows when ``variant == "trained"``)."""
    from spa_lite.train.geometry import chamfer, depth_points, sdf_mesh
    from spa_lite.utils.device import flush_denormals

    rows = []
    idx_all = sample_indices(len(dataset), max_samples)
    loader = DataLoader(torch.utils.data.Subset(dataset, idx_all), batch_size=1, shuffle=False)
    for i, batch in zip(idx_all, tqdm(loader, desc=f"held-out {variant}", disable=not progress, leave=False)):
        rgb, depth = batch["rgb"][0], batch["depth"][0]
        v = rgb.shape[0]
        if novel_view:
            if v < 2:
                raise ValueError(f"novel_view=True needs samples with >= 2 views, got {v}")
            src, tgt = list(range(v - 1)), [v - 1]
        else:
            src, tgt = None, None
        with flush_denormals():  # the renderer's sigmoid underflows into slow denormals once inv_s grows
            out = model.render_images(batch, chunk=chunk, features=features, source_views=src, target_views=tgt)
        idx = list(range(v)) if tgt is None else tgt
        rec = _view_rows(out["rgb"][0], out["depth"][0], rgb[idx], depth[idx], idx)
        meta = {"sample": i, "scene_id": batch["scene_id"][0], "family": batch["family"][0]}
        if geometry and not novel_view:
            mesh = sdf_mesh(out["sdf"][0, 0], out["bounds"][0])
            truth = depth_points(depth, batch["K"][0], batch["cam2world"][0], out["bounds"][0])
            nan = {"chamfer": math.nan, "accuracy": math.nan, "completeness": math.nan}
            geo = chamfer(None if mesh is None else mesh[0], truth) if len(truth) else nan
            meta.update(chamfer_m=geo["chamfer"], accuracy_m=geo["accuracy"], completeness_m=geo["completeness"])
        name = f"{variant}_novel" if novel_view else variant
        rows.append(pd.DataFrame({"variant": name, **meta, **rec}))
        if variant == "trained":
            b_rgb, b_d = _baseline(rgb[idx], depth[idx])
            base = _view_rows(b_rgb, b_d, rgb[idx], depth[idx], idx)
            rows.append(pd.DataFrame({"variant": "per_view_mean_novel" if novel_view else "per_view_mean",
                                      **{k: v for k, v in meta.items() if k not in PER_SAMPLE}, **base}))
    return pd.concat(rows, ignore_index=True)


@torch.no_grad()
def mae_records(model, dataset, variant: str, max_samples: int | None = None, seed: int = 0,
                progress: bool = True) -> pd.DataFrame:
    """Per-view PSNR on the masked patches of an MAE model (plus ``per_view_mean`` rows for ``trained``).
    The masks are drawn from ``seed`` and are the same for every variant."""
    rows = []
    g = torch.Generator().manual_seed(seed)
    for i in tqdm(sample_indices(len(dataset), max_samples), desc=f"held-out {variant}", disable=not progress,
                  leave=False):
        s = dataset[i]
        images = s["rgb"]
        rec = model.reconstruct(images, generator=g)
        masked = (rec["mask"].expand_as(images) > 0).float()  # [V, 3, H, W]
        npx = masked.flatten(1).sum(1)
        meta = {"sample": i, "scene_id": s["scene_id"], "family": s.get("family", "?")}
        sq = (((rec["pred"] - images) ** 2) * masked).flatten(1).sum(1)
        rows.append(pd.DataFrame({"variant": variant, **meta, "view": np.arange(images.shape[0]),
                                  "psnr": _psnr(sq, npx)}))
        if variant == "trained":
            mean_rgb = images.mean(dim=(2, 3), keepdim=True).expand_as(images)
            sq_b = (((mean_rgb - images) ** 2) * masked).flatten(1).sum(1)
            rows.append(pd.DataFrame({"variant": "per_view_mean", **meta, "view": np.arange(images.shape[0]),
                                      "psnr": _psnr(sq_b, npx)}))
    return pd.concat(rows, ignore_index=True)


@torch.no_grad()
def sup_records(model, dataset, variant: str, max_samples: int | None = None, progress: bool = True) -> pd.DataFrame:
    """Per-view scores of a supervised positive control on its own objective (module doc)."""
    from spa_lite.data.surface import angular_error_deg, normals_from_depth, world_points

    rows = []
    for i in tqdm(sample_indices(len(dataset), max_samples), desc=f"held-out {variant}", disable=not progress,
                  leave=False):
        s = dataset[i]
        if model.cfg.target == "state":  # standardised state from [CLS]: MSE, and R² over the dims
            enc = model.encoder.forward_encoder(s["rgb"], mask_ratio=0.0)
            err = (model.state_head(enc["cls"]).float() - s["state"].float()) ** 2  # [V, S]
            rows.append(pd.DataFrame({"variant": variant, "sample": i, "scene_id": s["scene_id"],
                                      "family": s.get("family", "?"), "view": np.arange(err.shape[0]),
                                      "state_mse": err.mean(1).numpy()}))
            continue
        rgb, depth, K, c2w = s["rgb"], s["depth"].float(), s["K"].float(), s["cam2world"].float()
        enc = model.encoder.forward_encoder(rgb, mask_ratio=0.0)
        out = model.head(enc["patch_tokens"], enc["grid"]).float()  # [V, C, H, W]
        valid = depth > 0
        meta = {"sample": i, "scene_id": s["scene_id"], "family": s.get("family", "?"), "view": np.arange(rgb.shape[0])}
        cols: dict[str, np.ndarray] = {}
        if model.cfg.target == "depth":
            pd_ = torch.exp(out[:, 0])
            ar, si, ang = [], [], []
            n_true, n_ok = normals_from_depth(depth, K)
            for v in range(rgb.shape[0]):
                m = valid[v]
                d, p = depth[v][m].double(), pd_[v][m].double()
                ar.append(float(((p - d).abs() / d).mean()) if m.any() else math.nan)
                ps = p * (d.median() / p.median().clamp_min(1e-12)) if m.any() else p
                si.append(float(((ps - d).abs() / d).mean()) if m.any() else math.nan)
                ok = n_ok[v]
                ang.append(float(angular_error_deg(out[v, 1:4].movedim(0, -1)[ok], n_true[v][ok]).mean())
                           if ok.any() else math.nan)
            cols = {"depth_abs_rel": np.array(ar), "depth_si_abs_rel": np.array(si), "normal_angle_deg": np.array(ang)}
        else:
            xyz = world_points(depth, K, c2w)
            err = (out.movedim(1, -1) - xyz).norm(dim=-1)  # [V, H, W]
            cols["xyz_error_m"] = np.array([float(err[v][valid[v]].mean()) if valid[v].any() else math.nan
                                            for v in range(rgb.shape[0])])
            pose = model.pose_head(enc["cls"]).float()  # [V, 12]
            u, _, vh = torch.linalg.svd(pose[:, :9].reshape(-1, 3, 3))
            r = u @ vh  # the nearest orthogonal matrix
            r = torch.where(torch.det(r)[:, None, None] < 0, u @ torch.diag(torch.tensor([1.0, 1.0, -1.0])) @ vh, r)
            rel = r.transpose(1, 2) @ c2w[:, :3, :3]
            cos = ((rel.diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2).clamp(-1, 1)
            cols["pose_rotation_deg"] = torch.rad2deg(torch.acos(cos)).numpy()
            cols["pose_centre_m"] = (pose[:, 9:] - c2w[:, :3, 3]).norm(dim=-1).numpy()
        rows.append(pd.DataFrame({"variant": variant, **meta, **cols}))
    return pd.concat(rows, ignore_index=True)


def untrained_model(run_dir: str | Path) -> torch.nn.Module:
    """The run's model at step 0: same configs and seed (and ``init_from`` weights), no training."""
    from spa_lite.configs import from_run_config
    from spa_lite.pretrain import build_model

    cfg = from_run_config(read_json(Path(run_dir) / "config.json"))
    if cfg.method not in ("spa", "mae", "sup"):
        raise ValueError(f"run {run_dir} has method={cfg.method!r}; only 'spa', 'mae' and 'sup' runs have a full model")
    return build_model(cfg).eval()


def evaluate_run(run_dir: str | Path, dataset, max_samples: int | None = None, novel_view: bool = True,
                 geometry: bool = True, chunk: int | None = None, seed: int = 0, progress: bool = True
                 ) -> pd.DataFrame:
    """Every variant's per-view rows for one run (module doc), with a ``run`` column."""
    from spa_lite.train.report import load_run_model

    trained, cfg = load_run_model(run_dir)
    untrained = untrained_model(run_dir)
    frames = []
    if cfg["method"] == "sup":
        for name, m in (("trained", trained), ("untrained", untrained)):
            frames.append(sup_records(m, dataset, name, max_samples, progress))
    elif cfg["method"] == "mae":
        for name, m in (("trained", trained), ("untrained", untrained)):
            frames.append(mae_records(m, dataset, name, max_samples, seed, progress))
    else:
        kw = dict(max_samples=max_samples, chunk=chunk, progress=progress, geometry=geometry)
        for name, m, feats in (("trained", trained, "image"), ("mean_features", trained, "mean"),
                               ("untrained", untrained, "image")):
            frames.append(spa_records(m, dataset, name, feats, **kw))
            if novel_view:
                frames.append(spa_records(m, dataset, name, feats, novel_view=True, **kw))
    df = pd.concat(frames, ignore_index=True)
    df.insert(0, "run", str(run_dir))
    return df


def summarize(records: pd.DataFrame, n_boot: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Intervals per variant and paired ``trained − control`` differences, per metric (module doc)."""
    out: dict[str, Any] = {"variants": {}, "differences": {}, "n_scenes": int(records["scene_id"].nunique()),
                           "n_runs": int(records["run"].nunique()), "level": 0.95}
    keys = ["run", "scene_id", "sample", "view"]
    for metric, lower in METRICS.items():
        if metric not in records.columns:
            continue
        data = records.dropna(subset=[metric])
        if metric in PER_SAMPLE:  # one value per sample: keep one row each
            data = data.drop_duplicates(subset=["variant", "run", "sample"])
        for variant, g in data.groupby("variant", sort=False):
            ci = bootstrap_ci(g[metric].to_numpy(), groups=g["scene_id"].to_numpy(), n_boot=n_boot, seed=seed)
            out["variants"].setdefault(variant, {})[metric] = ci.as_dict()
        for suffix in ("", "_novel"):
            ref = data[data["variant"] == f"trained{suffix}"]
            if ref.empty:
                continue
            for control in ("mean_features", "untrained", "per_view_mean"):
                other = data[data["variant"] == f"{control}{suffix}"]
                if other.empty:
                    continue
                m = ref.merge(other, on=keys if metric not in PER_SAMPLE else ["run", "scene_id", "sample"],
                              suffixes=("", "_c"))
                if m.empty:
                    continue
                d = paired_difference(m[metric].to_numpy(), m[f"{metric}_c"].to_numpy(),
                                      groups=m["scene_id"].to_numpy(), n_boot=n_boot, seed=seed)
                name = f"trained{suffix} − {control}{suffix}"
                out["differences"].setdefault(name, {})[metric] = {
                    **d.as_dict(), "verdict": verdict(d, f"trained{suffix}", f"{control}{suffix}", lower_is_better=lower)}
    return out


def compare(records_a: pd.DataFrame, records_b: pd.DataFrame, name_a: str = "a", name_b: str = "b",
            variant: str = "trained", n_boot: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Paired ``a − b`` per metric between two configurations scored on the same held-out views
    (e.g. two arms of a screen), for one ``variant``; runs (seeds) are averaged per view first."""
    out: dict[str, Any] = {}
    keys = ["scene_id", "sample", "view"]
    for metric, lower in METRICS.items():
        if metric not in records_a.columns or metric not in records_b.columns:
            continue
        k = keys if metric not in PER_SAMPLE else ["scene_id", "sample"]
        a = records_a[records_a["variant"] == variant].groupby(k)[metric].mean()
        b = records_b[records_b["variant"] == variant].groupby(k)[metric].mean()
        m = pd.concat([a.rename("a"), b.rename("b")], axis=1, join="inner").dropna().reset_index()
        if m.empty:
            continue
        d = paired_difference(m["a"].to_numpy(), m["b"].to_numpy(), groups=m["scene_id"].to_numpy(),
                              n_boot=n_boot, seed=seed)
        out[metric] = {**d.as_dict(), "verdict": verdict(d, name_a, name_b, lower_is_better=lower)}
    return out


def format_summary(summary: dict[str, Any], digits: int = 3) -> pd.DataFrame:
    """One row per variant / difference: each metric as "estimate [lo, hi]"."""
    def cell(d):
        return f"{d['estimate']:.{digits}f} [{d['lo']:.{digits}f}, {d['hi']:.{digits}f}]"

    rows = {}
    for section in ("variants", "differences"):
        for name, metrics in summary[section].items():
            rows[name] = {m: cell(v) for m, v in metrics.items()}
    return pd.DataFrame(rows).T.reindex(columns=[m for m in METRICS if any(m in r for r in rows.values())])


def heldout_report(run_dirs: Sequence[str | Path] | str | Path, dataset, out: str | Path | None = None,
                   max_samples: int | None = None, novel_view: bool = True, geometry: bool = True,
                   chunk: int | None = None, seed: int = 0, n_boot: int = 2000, progress: bool = True
                   ) -> dict[str, Any]:
    """Evaluate runs (e.g. pre-training seeds of one config) with their controls; write
    ``out/heldout_records.csv`` and ``out/heldout_report.json`` (atomically) and return the summary.
    A run whose records are already in ``out`` with the same parameters is not re-evaluated."""
    runs = [run_dirs] if isinstance(run_dirs, (str, Path)) else list(run_dirs)
    if not runs:
        raise ValueError("run_dirs=[] must name at least one run folder")
    if max_samples is not None:
        check_range("max_samples", max_samples, 1, integer=True)
    params = {"max_samples": max_samples, "novel_view": novel_view, "geometry": geometry, "seed": seed,
              "n_samples": len(dataset)}
    frames = []
    for r in runs:
        cache = None if out is None else Path(out) / "records" / f"{Path(r).resolve().as_posix().replace('/', '_')}.csv"
        meta = None if cache is None else cache.with_suffix(".json")
        if cache is not None and cache.is_file() and meta.is_file() and read_json(meta) == {
                **params, "checkpoint_mtime_ns": _mtime(r)}:
            frames.append(pd.read_csv(cache))
            continue
        df = evaluate_run(r, dataset, max_samples, novel_view, geometry, chunk, seed, progress)
        if cache is not None:
            atomic_write_csv(cache, df)
            atomic_write_json(meta, {**params, "checkpoint_mtime_ns": _mtime(r)})
        frames.append(df)
    records = pd.concat(frames, ignore_index=True)
    summary = summarize(records, n_boot=n_boot, seed=seed)
    summary["params"] = {**params, "runs": [str(r) for r in runs]}
    if out is not None:
        atomic_write_csv(Path(out) / "heldout_records.csv", records)
        atomic_write_json(Path(out) / "heldout_report.json", summary)
    return summary


def _mtime(run_dir) -> int:
    p = Path(run_dir) / "checkpoint.pt"
    return p.stat().st_mtime_ns if p.is_file() else 0


__all__ = ["compare", "sample_indices", "spa_records", "mae_records", "sup_records", "untrained_model", "evaluate_run", "summarize", "format_summary",
           "heldout_report", "METRICS"]
