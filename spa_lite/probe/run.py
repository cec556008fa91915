"""The zero-shot camera-pose probe end to end: features → pairs → probe per seed → results.

Layout of ``out`` for one encoder (the contract of ``python -m spa_lite.probe``)::

    out/result.json            encoder, translation_error / rotation_error_rad / rotation_error_deg
                               {per_seed, mean, std}, mean_predictor, params, environment
    out/pairs.csv              one row per (seed, held-out pair): errors and rotation angles
    out/seeds/seed_<s>.json    one finished seed (a rerun skips seeds whose params match)
    out/seeds/pairs_seed_<s>.csv

Several encoders: one such folder per encoder under ``out/<slug>/`` plus ``out/summary.csv``.
Errors are on the held-out (val) scenes; translation in normalised units (see
:mod:`spa_lite.probe.geometry`; ``translation_error_m`` gives metres); std is the
sample standard deviation over seeds (ddof = 1; 0 for a single seed).
"""
from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Literal, Sequence

import numpy as np
import pandas as pd
import torch
import torch.nn as nn

from spa_lite.probe.features import DEFAULT_CACHE, POOLINGS, cached_features, data_fingerprint, encoder_fingerprint
from spa_lite.probe.geometry import translation_scale
from spa_lite.probe.train import ProbeConfig, make_pairs, mean_predictor, pair_errors, predict, targets, train_probe
from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_csv, atomic_write_json, read_json
from spa_lite.utils.validate import check_choice, check_range

TranslationNorm = Literal["mean", "none"]
METRICS = ("translation_error", "translation_error_m", "rotation_error_rad", "rotation_error_deg")


def resolve_encoder(encoder: str | os.PathLike | nn.Module) -> tuple[nn.Module, str]:
    """A frozen encoder and its display name from a spec (run folder, checkpoint, ``random:...``) or a module."""
    if isinstance(encoder, nn.Module):
        return encoder, type(encoder).__name__
    from spa_lite import load_encoder

    return load_encoder(encoder), str(encoder)


def display_name(name: str) -> str:
    """A short label for tables and figures: ``random:...`` as is, a path by its run folder's name."""
    name = str(name)
    if name.startswith("random:") or "/" not in name:
        return name
    p = Path(name)
    if p.suffix == ".pt":
        p = p.parent
    # a generic run folder name ("run", as notebook 01 writes) takes its parent's name
    return p.parent.name if p.name in ("run", "runs") and p.parent.name else p.name


def slug(name: str) -> str:
    """A folder-safe name for an encoder spec: ``random:tiny:1`` → ``random_tiny_1``."""
    s = re.sub(r"[^A-Za-z0-9._-]+", "_", str(name).rstrip("/")).strip("_.")
    return s or "encoder"


def load_splits(data) -> tuple[object, object, str | None]:
    """(train, val, data_key) from a dataset folder (its ``train``/``val`` splits) or a (train, val) pair."""
    if isinstance(data, (str, os.PathLike)):
        p = Path(data)
        if not p.exists():
            raise ValueError(f"data={str(data)!r} does not exist; build one with spa_lite.data.build_dataset(...)")
        from spa_lite.data import load_dataset

        return load_dataset(p, split="train"), load_dataset(p, split="val"), data_fingerprint(p)
    if isinstance(data, (tuple, list)) and len(data) == 2:
        return data[0], data[1], None
    raise ValueError(f"data={data!r} must be a dataset folder or a (train, val) pair of datasets")


def _stats(values: Sequence[float]) -> dict:
    v = np.asarray(values, dtype=float)
    return {"per_seed": [float(x) for x in v], "mean": float(v.mean()),
            "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0}


def _errors_summary(err: dict[str, torch.Tensor], scale: float) -> dict[str, float]:
    t, r = err["translation_error"].double(), err["rotation_error_rad"].double()
    return {"translation_error": float(t.mean()), "translation_error_m": float(t.mean() * scale),
            "rotation_error_rad": float(r.mean()), "rotation_error_deg": float(torch.rad2deg(r).mean())}


def run_probe(encoder, data, out: str | os.PathLike, seeds: int = 3, seed: int = 0,
              cfg: ProbeConfig | None = None, pooling: str = "cls", image_size: int | None = None,
              translation_norm: TranslationNorm = "mean", cache_dir: str | os.PathLike | None = DEFAULT_CACHE,
              name: str | None = None, progress: bool = True) -> dict:
    """Probe one frozen encoder on a multi-view dataset; write and return ``result.json``'s dict.

    encoder: run folder / checkpoint / ``"random:<preset>[:<seed>]"`` / an ``nn.Module`` (not modified).
    data: a dataset folder (train split fits, val split scores) or a (train, val) pair of datasets.
    seeds: how many probe seeds (``seed``, ``seed+1``, ...); features are shared by all of them.
    """
    check_range("seeds", seeds, 1, integer=True)
    check_range("seed", seed, 0, integer=True)
    check_choice("pooling", pooling, POOLINGS)
    check_choice("translation_norm", translation_norm, ("mean", "none"))
    if image_size is not None:
        check_range("image_size", image_size, 1, integer=True)
    cfg = cfg or ProbeConfig()
    module, spec_name = resolve_encoder(encoder)
    name = name or spec_name
    train_ds, val_ds, data_key = load_splits(data)
    if data_key is None:
        cache_dir = None  # in-memory datasets have no identity to key a cache on
    feats = {}
    for split, ds in (("train", train_ds), ("val", val_ds)):
        feats[split] = cached_features(module, ds, f"{data_key}|{split}", pooling=pooling, cache_dir=cache_dir,
                                       image_size=image_size, progress=progress)
    tr = make_pairs(feats["train"]["features"], feats["train"]["cam2world"])
    va = make_pairs(feats["val"]["features"], feats["val"]["cam2world"])
    scale = translation_scale(tr["pose_a"].double(), tr["pose_b"].double()) if translation_norm == "mean" else 1.0
    y_tr, y_va = targets(tr, scale), targets(va, scale)
    params = {"encoder": name, "encoder_sha256": encoder_fingerprint(module),
              "data": str(data) if data_key is not None else "in-memory", "data_fingerprint": data_key,
              "pooling": pooling, "image_size": image_size, "translation_norm": translation_norm,
              "translation_scale_m": scale, "probe": cfg.to_dict(), "pairs": "ordered", "views": int(feats["train"]["features"].shape[1]),
              "feature_dim": int(feats["train"]["features"].shape[2]),
              "train_samples": len(train_ds), "val_samples": len(val_ds),
              "train_pairs": int(y_tr.shape[0]), "val_pairs": int(y_va.shape[0])}
    out = Path(out)
    seed_dir = out / "seeds"
    per_seed, frames = [], []
    for s in range(seed, seed + seeds):
        jpath, cpath = seed_dir / f"seed_{s}.json", seed_dir / f"pairs_seed_{s}.csv"
        if jpath.is_file() and cpath.is_file() and read_json(jpath).get("params") == params:
            per_seed.append(read_json(jpath)["errors"])
            frames.append(pd.read_csv(cpath))
            continue
        probe = train_probe(tr["x"], y_tr, cfg, seed=s, progress=progress, desc=f"probe seed {s}")
        pred = predict(probe, va["x"])
        err = pair_errors(pred, y_va)
        summary = _errors_summary(err, scale)
        vids = feats["val"]["view_ids"]
        df = pd.DataFrame({
            "encoder": name, "seed": s,
            "scene_id": [feats["val"]["scene_id"][i] for i in va["sample"].tolist()],
            "view_a": vids[va["sample"], va["view_a"]].numpy(), "view_b": vids[va["sample"], va["view_b"]].numpy(),
            "translation_error": err["translation_error"].numpy(),
            "rotation_error_rad": err["rotation_error_rad"].numpy(),
            "rotation_error_deg": np.rad2deg(err["rotation_error_rad"].numpy()),
            "true_angle_deg": np.rad2deg(err["true_angle_rad"].numpy()),
            "pred_angle_deg": np.rad2deg(err["pred_angle_rad"].numpy())})
        atomic_write_csv(cpath, df)
        atomic_write_json(jpath, {"seed": s, "errors": summary, "params": params})
        per_seed.append(summary)
        frames.append(df)
    base = _errors_summary(pair_errors(mean_predictor(y_tr, y_va.shape[0]), y_va), scale)
    result = {"encoder": name}
    for m in METRICS:
        result[m] = _stats([e[m] for e in per_seed])
    result["mean_predictor"] = base
    result["params"] = {**params, "seed": seed, "seeds": seeds}
    result["environment"] = environment_info()
    atomic_write_csv(out / "pairs.csv", pd.concat(frames, ignore_index=True))
    atomic_write_json(out / "result.json", result)
    return result


def run_probes(encoders: Sequence, data, out: str | os.PathLike, **kwargs) -> list[dict]:
    """:func:`run_probe` for several encoders (one folder each under ``out/<slug>``) + ``out/summary.csv``."""
    if isinstance(encoders, (str, os.PathLike, nn.Module)):
        encoders = [encoders]
    if len(encoders) == 0:
        raise ValueError("encoders=[] must name at least one encoder")
    names = [slug(e if not isinstance(e, nn.Module) else type(e).__name__) for e in encoders]
    if len(set(names)) != len(names):
        raise ValueError(f"encoders={list(map(str, encoders))} give duplicate folder names {names}")
    results = [run_probe(e, data, Path(out) / n, **kwargs) for e, n in zip(encoders, names)]
    atomic_write_csv(Path(out) / "summary.csv", summary_frame(results))
    return results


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


def read_pairs(out: str | os.PathLike) -> dict[str, pd.DataFrame]:
    """Encoder name → its per-pair frame (``pairs.csv``) under a probe output folder."""
    return {read_json(d / "result.json")["encoder"]: pd.read_csv(d / "pairs.csv") for d in _result_dirs(out)}


def summary_frame(results: Sequence[dict]) -> pd.DataFrame:
    """Long frame: encoder, metric, mean, std, n_seeds (plus the mean-predictor baseline)."""
    rows = []
    for r in results:
        for m in METRICS:
            rows.append({"encoder": r["encoder"], "metric": m, "mean": r[m]["mean"], "std": r[m]["std"],
                         "n_seeds": len(r[m]["per_seed"]), "mean_predictor": r["mean_predictor"][m]})
    return pd.DataFrame(rows)


def format_table(results: Sequence[dict], digits: int = 2) -> pd.DataFrame:
    """The paper's tab:camera-pose shape: rows Trans. (×1e-2), Rot. (×1e-1 rad), Rot. (deg); columns encoders.

    Cells are "mean±std" over seeds, scaled like the paper's table header says.
    """
    rows = {"Trans. (×e-2, norm.)": ("translation_error", 1e2), "Rot. (×e-1, rad)": ("rotation_error_rad", 1e1),
            "Rot. (deg)": ("rotation_error_deg", 1.0)}
    table = {}
    for r in results:
        table[display_name(r["encoder"])] = [f"{r[m]['mean'] * k:.{digits}f}±{r[m]['std'] * k:.{digits}f}" for m, k in rows.values()]
        table.setdefault("mean predictor", [f"{r['mean_predictor'][m] * k:.{digits}f}" for m, k in rows.values()])
    df = pd.DataFrame(table, index=list(rows))
    cols = [c for c in df.columns if c != "mean predictor"] + ["mean predictor"]
    return df[cols]


__all__ = ["display_name", "run_probe", "run_probes", "read_results", "read_pairs", "summary_frame", "format_table", "resolve_encoder", "slug",
           "load_splits", "METRICS"]
