"""Encoders trained once, long, and shipped with the kit (issue 16).

A *recipe* is a pre-training run: method, preset, overrides, total steps and the steps at which a
snapshot is released. ``train_recipe`` runs (or resumes) it in ``results/zoo/runs/<recipe>``; the
runner resumes bit-identically, so the long runs accumulate across sittings. A *release* is one
snapshot's EMA encoder, stored as float16 under ``data/encoders/<name>/`` with a card
(``card.json``: the run's full config, the dataset's parameters, the steps and CPU-hours it took,
its held-out report with controls, reference features for the loading test, a sha256) and its loss
curve. ``load_encoder("zoo:<name>")`` (and so every CLI that takes an encoder) loads a release
after checking its sha256; the weights are a cache, never a mystery: ``python -m spa_lite.zoo
regenerate <name>`` prints the command that rebuilds them.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Union

import numpy as np
import torch
import tyro


# the catalogue (where releases live, their cards, the manifest), re-exported: spa_lite.zoo is the one name
from spa_lite.zoo_catalog import (CARD_FILE, CURVE_FILE, ENCODER_FILE, FORMAT, MANIFEST, REFERENCE_FILE,
                                  default_zoo_dir, list_releases, read_card, read_manifest, record_in_manifest,
                                  sha256_file, zoo_dir, zoo_path)
# Images every release is checked on (shipped once; drawn from the held-out mix, see reference_images)
REFERENCE_IMAGES = "reference_images.npz"

# The data every recipe trains on: four families, equal shares, 384 scenes (4x the study's mix).
ZOO_DATA: dict[str, Any] = dict(mix={"rooms": 0.25, "tabletop": 0.25, "objects": 0.25, "metaworld": 0.25},
                                scenes=384, views=4, size=64, seed=0)

# name -> recipe. Releases are named "<recipe>-<k>k" (e.g. spa-tiny-2k).
RECIPES: dict[str, dict[str, Any]] = {
    "mae-tiny": dict(method="mae", preset="tiny", steps=5000, releases=(2000, 5000), overrides={}),
    "spa-tiny": dict(method="spa", preset="tiny", steps=5000, releases=(1000, 2000, 5000), overrides={}),
    # the paper's setup at lite scale: SPA started from our MAE (App. E.2: layer decay 0.8)
    "spa-tiny-maeinit": dict(method="spa", preset="tiny", steps=2000, releases=(1000, 2000),
                             overrides={"init_from": "zoo-run:mae-tiny@2000", "layer_decay": 0.8}),
    # the same with the leak-free box (issue 9): cameras + per-family depth range, so depth can only
    # come from the images; starts from the mae-tiny-2k release (the float16 copy of mae-tiny@2000)
    "spa-tiny-maeinit-leakfree": dict(method="spa", preset="tiny", steps=2000, releases=(1000, 2000),
                                      overrides={"init_from": "zoo:mae-tiny-2k", "layer_decay": 0.8,
                                                 "bounds_mode": "cameras"}),
    # a second seed of the MAE-initialised arm (the SPA stage's seed: sampling, masks, rays, init of the
    # volume and heads; the same MAE start, the mae-tiny-2k release): does the largest effect replicate?
    "spa-tiny-maeinit-seed1": dict(method="spa", preset="tiny", steps=2000, releases=(2000,),
                                   overrides={"init_from": "zoo:mae-tiny-2k", "layer_decay": 0.8, "seed": 1}),
    "spa-tiny-maeinit-leakfree-seed1": dict(method="spa", preset="tiny", steps=2000, releases=(2000,),
                                            overrides={"init_from": "zoo:mae-tiny-2k", "layer_decay": 0.8,
                                                       "bounds_mode": "cameras", "seed": 1}),
    # positive controls (issue 26): the same encoder, data, batch, steps and optimiser, trained on
    # ground-truth 3D labels the methods never see; instrument calibrators, never competitors
    "sup-depth": dict(method="sup", preset="tiny", steps=5000, releases=(2000, 5000),
                      overrides={"model.target": "depth"}),
    "sup-xyz": dict(method="sup", preset="tiny", steps=5000, releases=(2000, 5000),
                    overrides={"model.target": "xyz"}),
    # the embodied instruments' positive control: [CLS] regresses the state behind Meta-World demo frames
    # (demo seed family 7, disjoint from the BC demos' 0 and every evaluation seed; spa_lite.embodied.state_frames)
    "sup-state-metaworld": dict(method="sup", preset="tiny", steps=5000, releases=(5000,),
                                overrides={"model.target": "state"}, data="metaworld-demos"),
    # the same on 10x the episodes (30 demos a task): the 3-demo control decodes held-out frames at R² 0.80-0.86
    # only, and BC on its decoded state is no better than random init (scripts/bc_decoded.py)
    "sup-state-metaworld-30": dict(method="sup", preset="tiny", steps=5000, releases=(5000,),
                                   overrides={"model.target": "state"}, data="metaworld-demos", demos=30),
    # DMControl's: [CLS] regresses reacher-easy's 6-D state behind frames of its SAC expert's demos (demo seed family
    # 7; the BC demos are family 0), the DMC BC instrument's positive control on that task. 30 episodes (30 targets)
    # were measured too few: held-out state MSE 1.73 [0.82, 2.59] against its untrained 1.53 (it memorised them)
    "sup-state-dmc-reacher": dict(method="sup", preset="tiny", steps=5000, releases=(5000,),
                                  overrides={"model.target": "state", "model.state_dim": 6}, data="dmc-demos",
                                  tasks=("reacher-easy",), demos=300),
    # the same on cheetah-run (17-D state) behind frames of its retrained SAC expert (issue 30): the control of the
    # cheetah-run BC instrument, whose expert now runs at the task's usual level
    "sup-state-dmc-cheetah": dict(method="sup", preset="tiny", steps=5000, releases=(5000,),
                                  overrides={"model.target": "state", "model.state_dim": 17}, data="dmc-demos",
                                  tasks=("cheetah-run",), demos=300),
    # Adroit relocate's: [CLS] regresses the 39-D observation behind vil_camera frames of its DAgger student's demos
    # (demo seed family 7; the BC demos are family 0; issue 30): the relocate BC instrument's positive control
    "sup-state-adroit-relocate": dict(method="sup", preset="tiny", steps=5000, releases=(5000,),
                                      overrides={"model.target": "state", "model.state_dim": 39}, data="adroit-demos",
                                      tasks=("relocate",), demos=300),
    # Adroit pen's: the 45-D observation behind vil_camera frames of its demo expert's demos (the SAC actor plus its
    # simulator lookahead; demo seed family 7, the BC demos are family 0): the pen BC instrument's positive control
    "sup-state-adroit-pen": dict(method="sup", preset="tiny", steps=5000, releases=(5000,),
                                 overrides={"model.target": "state", "model.state_dim": 45}, data="adroit-demos",
                                 tasks=("pen",), demos=300),
}
POSITIVE_CONTROLS = ("sup-depth", "sup-xyz", "sup-state-metaworld", "sup-state-metaworld-30",
                     "sup-state-dmc-reacher", "sup-state-dmc-cheetah", "sup-state-adroit-relocate",
                     "sup-state-adroit-pen")  # calibrators


def recipe_dataset(name: str, progress: bool = True, heldout: bool = False):
    """The data recipe ``name`` trains on (a dataset folder, or for ``sup-state-metaworld`` the demo frames);
    ``heldout=True``: the held-out counterpart its card is scored on (None where the release takes a folder)."""
    r = RECIPES[name]
    if r.get("data") in ("metaworld-demos", "dmc-demos", "adroit-demos"):
        from spa_lite.embodied.state_frames import HELDOUT_SEED, TRAIN_SEED, DemoFrames

        suite = r["data"].split("-")[0]
        kw = dict(suite=suite, tasks=r.get("tasks")) if suite != "metaworld" else {}
        train = DemoFrames(seed=TRAIN_SEED, demos=r.get("demos", 3), progress=progress, **kw)
        if heldout:  # DMC: 5 held-out episodes (one task; Meta-World's 1 a task over its five tasks)
            n = 5 if suite != "metaworld" else 1
            return DemoFrames(seed=HELDOUT_SEED, demos=n, stats=train.stats, progress=progress, **kw)
        return train
    return None if heldout else zoo_dataset(progress)


def run_dir(recipe: str, root: str | Path = "results/zoo") -> Path:
    return Path(root) / "runs" / recipe


def _resolve_init(value: Any, root: str | Path) -> Any:
    """``zoo-run:<recipe>@<step>`` → that recipe's snapshot folder (which must exist)."""
    if not (isinstance(value, str) and value.startswith("zoo-run:")):
        return value
    from spa_lite.train.loop import snapshot_dir

    recipe, _, step = value[len("zoo-run:"):].partition("@")
    path = snapshot_dir(run_dir(recipe, root), int(step))
    if not (path / "checkpoint.pt").is_file():
        raise ValueError(f"init_from={value!r}: snapshot {path} does not exist yet; train recipe {recipe!r} "
                         f"to step {step} first")
    return str(path)


def zoo_dataset(progress: bool = True) -> Path:
    from spa_lite.data import build_dataset

    return build_dataset(progress=progress, **ZOO_DATA)


def train_recipe(name: str, root: str | Path = "results/zoo", stop_after: int | None = None,
                 progress: bool = True) -> Path:
    """Run or resume recipe ``name``; snapshots at its release steps land in ``<run>/snapshots``."""
    from spa_lite.pretrain import run
    from spa_lite.utils.validate import check_choice

    check_choice("recipe", name, tuple(RECIPES))
    r = RECIPES[name]
    overrides = {k: _resolve_init(v, root) for k, v in r["overrides"].items()}
    return run(r["method"], r["preset"], data=recipe_dataset(name, progress), out=run_dir(name, root), steps=r["steps"],
               stop_after=stop_after, progress=progress, snapshot_steps=list(r["releases"]), **overrides)


def release_name(recipe: str, step: int) -> str:
    return f"{recipe}-{step // 1000}k" if step % 1000 == 0 else f"{recipe}-{step}"


def reference_images(root: str | Path | None = None) -> torch.Tensor:
    """The shipped check images [N, 3, H, W] in [0, 1]."""
    root = Path(root) if root is not None else zoo_dir()
    with np.load(root / REFERENCE_IMAGES) as z:
        return torch.from_numpy(z["rgb"].astype(np.float32) / 255.0)


def make_reference_images(dataset, root: str | Path | None = None, samples: int = 4) -> Path:
    """Write the check images once: every view of ``samples`` evenly spread samples, as uint8."""
    import io

    from spa_lite.train.heldout import sample_indices
    from spa_lite.utils.io import atomic_write_bytes

    root = Path(root) if root is not None else zoo_dir()
    rgb = torch.cat([dataset[i]["rgb"] for i in sample_indices(len(dataset), samples)])  # [N, 3, H, W]
    buf = io.BytesIO()
    np.savez_compressed(buf, rgb=(rgb.clamp(0, 1) * 255).round().to(torch.uint8).numpy())
    atomic_write_bytes(root / REFERENCE_IMAGES, buf.getvalue())
    return root / REFERENCE_IMAGES


@torch.no_grad()
def reference_features(encoder, images: torch.Tensor) -> dict[str, np.ndarray]:
    """[CLS] and mean patch token of each check image (float32)."""
    encoder.eval()
    out = encoder.forward_features(images)
    return {"cls": out["cls"].float().numpy(), "mean": out["patch_tokens"].float().mean(1).numpy()}


def feature_agreement(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> dict[str, float]:
    """Largest absolute difference and relative L2 error (‖a − b‖ / ‖a‖) over both poolings."""
    da = np.concatenate([a[k].ravel() for k in ("cls", "mean")]).astype(np.float64)
    db = np.concatenate([b[k].ravel() for k in ("cls", "mean")]).astype(np.float64)
    return {"max_abs": float(np.abs(da - db).max()), "rel_l2": float(np.linalg.norm(da - db) / np.linalg.norm(da))}


def release(recipe: str, step: int, root: str | Path = "results/zoo", dest: str | Path | None = None,
            heldout: Any = None, max_samples: int = 16, name: str | None = None, run: str | Path | None = None,
            progress: bool = True) -> Path:
    """Release the snapshot of ``recipe`` at ``step`` as ``dest/<name>``: float16 EMA encoder, card,
    curve, reference features. ``heldout``: a dataset (folder) scored with the held-out report and its
    controls, recorded in the card (None: no report). ``run``: the run folder (default the recipe's).
    Everything is written into a temporary folder first and moved into place at the end."""
    import dataclasses

    import pandas as pd

    from spa_lite.model.encoder import load_checkpoint_encoder as load_encoder
    from spa_lite.train.loop import snapshot_dir
    from spa_lite.utils.io import atomic_torch_save, read_json
    from spa_lite.utils.validate import check_range

    check_range("step", step, 1, integer=True)
    dest = Path(dest) if dest is not None else zoo_dir()
    run = Path(run) if run is not None else run_dir(recipe, root)
    snap = snapshot_dir(run, step)
    if not (snap / "checkpoint.pt").is_file():
        raise ValueError(f"step={step}: no snapshot {snap}; snapshots of {run}: "
                         f"{sorted(p.name for p in (run / 'snapshots').glob('step_*'))}")
    name = name or release_name(recipe, step)
    enc32 = load_encoder(snap)  # the snapshot's EMA encoder, float32
    dest.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}.", dir=dest))
    try:
        state16 = {k: v.half() if v.is_floating_point() else v for k, v in enc32.state_dict().items()}
        atomic_torch_save({"format": FORMAT, "encoder_config": dataclasses.asdict(enc32.config), "encoder_ema": state16},
                          tmp / ENCODER_FILE)
        enc16 = load_encoder(tmp / ENCODER_FILE)
        images = reference_images(dest)
        f32, f16 = reference_features(enc32, images), reference_features(enc16, images)
        np.savez(tmp / REFERENCE_FILE, **{f"fp32_{k}": v for k, v in f32.items()},
                 **{f"fp16_{k}": v for k, v in f16.items()})
        metrics = pd.read_csv(snap / "metrics.csv")
        cols = ["step"] + [c for c in metrics.columns if c.startswith(("loss", "metric/"))] + ["lr", "grad_norm"]
        metrics[[c for c in cols if c in metrics.columns]].to_csv(tmp / CURVE_FILE, index=False)
        cfg = read_json(snap / "config.json")
        data_params = None
        man = Path(cfg.get("data", "")) / "manifest.json"
        if man.is_file():
            data_params = json.loads(man.read_text())["params"]
        card = {
            "format": FORMAT, "name": name, "recipe": recipe, "step": int(step), "method": cfg["method"],
            "config": cfg, "dataset_params": data_params,
            "cpu_hours": float(metrics["cpu_s"].sum() / 3600), "wall_hours": float(metrics["elapsed_s"].iloc[-1] / 3600),
            "environment": read_json(snap / "environment.json") if (snap / "environment.json").is_file() else None,
            "sha256": sha256_file(tmp / ENCODER_FILE), "size_bytes": (tmp / ENCODER_FILE).stat().st_size,
            "dtype": "float16",
            "fp16_vs_fp32": feature_agreement(f32, f16),
            "regenerate": [f"OMP_NUM_THREADS=1 python scripts/train_zoo.py --only {recipe}",
                           f"python -m spa_lite.zoo release {recipe} {step}"],
            "heldout": None,
            "role": ("positive control: an instrument calibrator trained on ground-truth 3D labels the paper's "
                     "methods never see; never a competitor" if recipe in POSITIVE_CONTROLS else "method"),
        }
        if heldout is None and RECIPES.get(recipe, {}).get("data", "").endswith("-demos"):
            heldout = recipe_dataset(recipe, progress, heldout=True)  # a state control's own held-out frames
        if heldout is not None:
            from spa_lite.train.heldout import format_summary, heldout_report
            from spa_lite.pretrain import open_dataset

            ds, desc = open_dataset(heldout, "all")
            rep = heldout_report([snap], ds, out=Path(root) / "reports" / name, max_samples=max_samples,
                                 progress=progress)
            card["heldout"] = {"data": desc, "summary": rep,
                               "table": format_summary(rep).to_dict(orient="index")}
        (tmp / CARD_FILE).write_text(json.dumps(card, indent=2, default=str))
        final = dest / name
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
        if dest.resolve() == default_zoo_dir().resolve():
            record_in_manifest(name, card["sha256"], card["size_bytes"])
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return dest / name


def verify_release(name: str, root: str | Path | None = None) -> dict[str, float]:
    """Load ``zoo:<name>`` (sha256 checked) and recompute its features on the check images; returns
    the agreement with the recorded float16 features and with the float32 ones."""
    from spa_lite.model.encoder import load_checkpoint_encoder

    root = Path(root) if root is not None else zoo_dir()
    enc = load_checkpoint_encoder(zoo_path(name, root))
    got = reference_features(enc, reference_images(root))
    with np.load(root / name / REFERENCE_FILE) as z:
        f16 = {k: z[f"fp16_{k}"] for k in ("cls", "mean")}
        f32 = {k: z[f"fp32_{k}"] for k in ("cls", "mean")}
    return {**{f"vs_fp16_{k}": v for k, v in feature_agreement(f16, got).items()},
            **{f"vs_fp32_{k}": v for k, v in feature_agreement(f32, got).items()}}


def export_timm(name: str, out: str | Path, root: str | Path | None = None) -> Path:
    """Release ``name`` as a timm ``VisionTransformer`` state dict (``.safetensors``, float32): the kit's ViT
    maps onto timm's exactly (:mod:`spa_lite.model.timm_keys`), so ``mae:<out>`` (or
    ``timm.models.vision_transformer.VisionTransformer(**kwargs)`` with the kwargs in the file's metadata)
    gives the release's features. The metadata also records the release and both sha256."""
    from safetensors.torch import save_file

    from spa_lite.model.encoder import load_checkpoint_encoder
    from spa_lite.model.timm_keys import timm_kwargs, to_timm_state_dict
    from spa_lite.utils.io import atomic_path

    root = Path(root) if root is not None else zoo_dir()
    weights = zoo_path(name, root)
    enc = load_checkpoint_encoder(weights)
    out = Path(out)
    if out.suffix != ".safetensors":
        raise ValueError(f"out={str(out)!r} must end in .safetensors")
    state = {k: v.float().contiguous() for k, v in to_timm_state_dict(enc).items()}
    meta = {"format": "timm VisionTransformer state dict", "release": name, "release_sha256": sha256_file(weights),
            "timm_kwargs": json.dumps(timm_kwargs(enc.config)), "load_with": f"mae:{out.name}"}
    with atomic_path(out) as tmp:
        save_file(state, str(tmp), metadata=meta)
    return out


@dataclass
class ListCmd:
    """the shipped releases with their steps, CPU-hours and size"""


@dataclass
class ReleaseCmd:
    """release a recipe's snapshot into data/encoders"""

    recipe: tyro.conf.Positional[str]
    """a recipe of spa_lite.zoo.RECIPES"""
    step: tyro.conf.Positional[int]
    """the snapshot's step"""
    root: str = "results/zoo"
    """where the recipes' run folders live"""
    heldout: str | None = None
    """held-out dataset folder for the card's report"""
    max_samples: int = 16
    """held-out samples the card's report scores"""


@dataclass
class VerifyCmd:
    """check sha256 and reference features of releases (default all)"""

    names: tyro.conf.Positional[tuple[str, ...]] = ()
    """releases to check (none: all)"""


@dataclass
class RegenerateCmd:
    """print the commands that rebuild a release"""

    name: tyro.conf.Positional[str]
    """a release"""


@dataclass
class ExportTimmCmd:
    """write a release as a timm VisionTransformer state dict (.safetensors)"""

    name: tyro.conf.Positional[str]
    """a release"""
    out: str
    """the .safetensors file to write"""


ZooCommand = Union[Annotated[ListCmd, tyro.conf.subcommand("list")], Annotated[ReleaseCmd, tyro.conf.subcommand("release")],
                   Annotated[VerifyCmd, tyro.conf.subcommand("verify")],
                   Annotated[RegenerateCmd, tyro.conf.subcommand("regenerate")],
                   Annotated[ExportTimmCmd, tyro.conf.subcommand("export-timm")]]


def main(argv: list[str] | None = None) -> int:
    import sys

    from spa_lite.utils.tyro_cli import parse_cli
    from spa_lite.utils.validate import check_choice

    a, code = parse_cli(ZooCommand, argv, prog="python -m spa_lite.zoo", description=__doc__)
    if a is None:
        return code
    try:
        if isinstance(a, ListCmd):
            broken = 0
            for n in list_releases():
                try:
                    c = read_card(n)
                except ValueError as e:  # one bad card does not hide the others
                    broken += 1
                    print(f"{n:24s} BROKEN {e}")
                    continue
                print(f"{n:24s} {c['method']:4s} step={c['step']:6d} cpu_h={c['cpu_hours']:.2f} "
                      f"{c['size_bytes'] / 1e6:.1f} MB sha256={c['sha256'][:12]}")
            return 1 if broken else 0
        elif isinstance(a, ReleaseCmd):
            check_choice("recipe", a.recipe, list(RECIPES))
            print(release(a.recipe, a.step, root=a.root, heldout=a.heldout, max_samples=a.max_samples))
        elif isinstance(a, VerifyCmd):
            bad = 0
            failed = 0
            for n in a.names or list_releases():
                try:
                    agree = verify_release(n)
                except ValueError as e:  # named on stderr; the other releases are still checked
                    failed += 1
                    print(f"error: {e}", file=sys.stderr)
                    continue
                ok = agree["vs_fp16_max_abs"] <= 1e-4
                bad += not ok
                print(f"{n:24s} {'ok' if ok else 'MISMATCH'} " + " ".join(f"{k}={x:.2e}" for k, x in agree.items()))
            return 2 if failed else 1 if bad else 0
        elif isinstance(a, ExportTimmCmd):
            from spa_lite.utils.validate import check_out_dir

            check_out_dir("out", Path(a.out).parent)
            print(export_timm(a.name, a.out))
        else:
            print("\n".join(read_card(a.name)["regenerate"]))
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


__all__ = ["RECIPES", "ZOO_DATA", "run_dir", "train_recipe", "zoo_dataset", "zoo_dir", "list_releases", "read_card",
           "zoo_path", "release", "POSITIVE_CONTROLS", "release_name", "verify_release", "reference_images", "make_reference_images",
           "reference_features", "feature_agreement", "sha256_file", "export_timm", "MANIFEST", "read_manifest", "record_in_manifest",
           "default_zoo_dir"]


if __name__ == "__main__":
    raise SystemExit(main())
