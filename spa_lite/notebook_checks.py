"""One validator per notebook: what its first cell refuses, before any work (issue 28).

Each kit notebook's second cell calls :func:`check_notebook` with its parameters (``globals()``), and a sweep
(:func:`spa_lite.sweep_grid.plan_sweep`) calls the same function on every grid point before the first runs: one
check for the notebook, the sweep and the study. A validator takes one point's full parameter dict (the
notebook's defaults beneath, a sweep's values on top) and calls the library's own config / validation code for
that notebook, minus any work (no dataset built, no model or checkpoint loaded, no file read); a bad value
raises the library's ``ValueError``, which names the parameter, the value and what is allowed. ``VALIDATORS``
maps a notebook's file stem (``01_pretrain``) to its check; :func:`register` adds one (a user's notebook).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

# a validator raises ValueError for a bad value; it may return the folders outside out_dir the point
# writes and another point may write too (run folders shared by configuration), so that a parallel
# sweep can refuse two points writing one folder at once
Validator = Callable[[dict[str, Any]], "Iterable[str] | None"]
VALIDATORS: dict[str, Validator] = {}


def register(stem: str) -> Callable[[Validator], Validator]:
    """Decorator: ``fn`` validates the parameters of ``notebooks/<stem>.ipynb``."""
    def deco(fn: Validator) -> Validator:
        VALIDATORS[stem] = fn
        return fn
    return deco


def validator_for(notebook: str | os.PathLike) -> Validator | None:
    return VALIDATORS.get(Path(notebook).stem)




def check_notebook(stem: str, params: Mapping[str, Any]) -> list[str]:
    """Run ``notebooks/<stem>.ipynb``'s validator on ``params`` (a notebook passes ``globals()``); the shared
    folders the point writes, sorted ([] when none, or the notebook has no validator)."""
    fn = VALIDATORS.get(stem)
    if fn is None:
        return []
    try:
        return sorted(fn(dict(params)) or [])
    except KeyError as e:  # the notebook no longer declares a parameter its validator reads
        raise ValueError(f"the validator of {stem}.ipynb reads parameter {e.args[0]!r}, which the notebook does "
                         f"not declare; update spa_lite.notebook_checks") from None
    except TypeError as e:  # e.g. a list where the library expects a number
        raise ValueError(f"a parameter of {stem}.ipynb has the wrong type: {e}") from None


@register("00_data_tour")
def _data_tour(p: dict[str, Any]) -> None:
    from spa_lite.data import FAMILIES, check_family, resolve_params

    if not isinstance(p["families"], list) or not p["families"]:
        raise ValueError(f"families={p['families']!r} must be a non-empty list; allowed: {sorted(FAMILIES)} or "
                         f"real folders scannet:<dir> / nerfstudio:<dir>")
    for f in p["families"]:
        check_family(f, "families")
        resolve_params(family=f, scenes=p["scenes"], views=p["views"], size=p["size"], seed=p["seed"])


@register("01_pretrain")
def _pretrain(p: dict[str, Any]) -> None:
    from spa_lite import pretrain
    from spa_lite.configs import make_config, notebook_overrides
    from spa_lite.data import resolve_params
    from spa_lite.utils.validate import check_choice, check_range

    method, seeds = p["method"], p["seeds"]
    check_choice("method", method, pretrain.METHODS)
    check_choice("bounds_mode", p["bounds_mode"], ["depth", "cameras"])
    check_choice("if_changed", p["if_changed"], pretrain.IF_CHANGED)
    if (not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and s >= 0 for s in seeds)
            or len(set(seeds)) != len(seeds)):
        raise ValueError(f"seeds={seeds!r} must be a non-empty list of distinct integers >= 0")
    check_range("layer_decay", p["layer_decay"], 0.0, 1.0)
    check_range("heldout_samples", p["heldout_samples"], 0, integer=True)
    if p["heldout_seed"] == p["seed"]:
        raise ValueError(f"heldout_seed={p['heldout_seed']} equals seed={p['seed']}; allowed: another seed "
                         f"(held-out scenes must be unseen)")
    if not isinstance(p["options"], dict):
        raise ValueError(f"options={p['options']!r} must be a dict of config fields")
    data = dict(mix=p["mix"], views=p["views"], size=p["size"])
    resolve_params(scenes=p["scenes"], seed=p["seed"], **data)
    resolve_params(scenes=p["heldout_scenes"], seed=p["heldout_seed"], **data)
    overrides = notebook_overrides(method, mask_ratio=p["mask_ratio"], color_loss=p["color_loss"],
                                   depth_loss=p["depth_loss"], semantic_loss=p["semantic_loss"],
                                   bounds_mode=p["bounds_mode"], batch_size=p["batch_size"], lr=p["lr"],
                                   init_from=p["init_from"], layer_decay=p["layer_decay"], options=p["options"])
    for s in seeds:  # what pretrain.run resolves before any work
        cfg = make_config(method, p["preset"], {**overrides, "train.steps": p["steps"], "train.seed": s})
        if method != "random":  # the encoder's input side is the data's (pretrain.run checks it on the dataset)
            pretrain.check_image_size(cfg.encoder.img_size, p["size"], f"size={p['size']}")


@register("02_camera_pose_probe")
def _probe(p: dict[str, Any]) -> None:
    from spa_lite.data import resolve_params
    from spa_lite.probe import ProbeConfig, dataset_options
    from spa_lite.probe.controls import parse_control
    from spa_lite.probe.protocol import check_data_family
    from spa_lite.probe.features import check_pooling
    from spa_lite.utils.device import DEVICES
    from spa_lite.utils.validate import check_choice, check_range

    check_range("views", p["views"], 2, integer=True)
    check_range("seeds", p["seeds"], 1, integer=True)
    check_range("n_boot", p["n_boot"], 1, integer=True)
    check_choice("device", p["device"], DEVICES)  # CUDA's presence is checked where it runs
    for q in p["poolings"]:
        check_pooling(q, "poolings")
    for c in p["controls"]:
        parse_control(c)
    ProbeConfig(epochs=p["epochs"], batch_size=p["batch_size"])
    view_options = dataset_options(p["protocol"], window=p["window"])
    data = resolve_params(family=p["family"], scenes=p["scenes"], views=p["views"], size=p["size"], seed=p["data_seed"],
                   interval=p["interval"], **view_options)
    check_data_family(data, p["protocol"], f"family={p['family']!r}",  # run_probes would refuse it after the build
                      any_family=p["any_family"], override="i.e. family='objects', or any_family=True to probe it anyway")
    from spa_lite.probe.dense import HEADS, TASKS, DenseProbeConfig

    for t in p.get("dense_tasks", []):
        check_choice("dense_tasks", t, TASKS)
    for h in p.get("dense_heads", []):
        check_choice("dense_heads", h, HEADS)
    if p.get("dense_tasks"):
        check_range("dense_scenes", p["dense_scenes"], 10, integer=True)  # a val and a held-out scene at least
        DenseProbeConfig(epochs=p["dense_epochs"])


@register("03_feature_maps")
def _feature_maps(p: dict[str, Any]) -> None:
    from spa_lite.data import resolve_params
    from spa_lite.probe.feature_maps import check_parameters

    check_parameters(p["encoders"], p["controls"] + p["picture_controls"], p["views"], p["scenes"],
                     p["score_samples"], p["points_per_pair"], p["depth_tol"], p["similarity"], p["n_boot"],
                     p["level"])
    if not p["data"]:
        resolve_params(family=p["family"], scenes=p["scenes"], views=p["views"], size=p["size"], seed=p["data_seed"])


@register("04_embodied_eval")
def _embodied(p: dict[str, Any]) -> None:
    from spa_lite.embodied.compare import CEILING
    from spa_lite.embodied.runner import EmbodiedConfig
    from spa_lite.utils.device import DEVICES
    from spa_lite.utils.validate import check_choice

    # comparison_configs' checks without check_encoders (which loads every encoder)
    check_choice("device", p["device"], DEVICES)  # CUDA's presence is checked where it runs
    encoders, ceiling = p["encoders"], p["ceiling"]
    if isinstance(encoders, str) or not isinstance(encoders, list) or not encoders:
        raise ValueError(f"encoders={encoders!r} must be a non-empty list of encoder specs")
    if not isinstance(ceiling, bool):
        raise ValueError(f"ceiling={ceiling!r} must be a bool (True or False)")
    sized = {k: p[k] for k in ("demos", "episodes", "seeds", "epochs", "horizon") if p[k]}
    options = dict(tasks=p["tasks"], size=p["size"], score=p["score"], eval_every=p["eval_every"],
                   workers=p["workers"], demo_seed=p["seed"], **sized)
    cfgs = [EmbodiedConfig.from_budget(p["budget"], encoder=str(e), **options) for e in encoders]
    if ceiling:
        kw = {k: v for k, v in options.items() if k != "size"}
        cfgs.append(EmbodiedConfig.from_budget(p["budget"], obs_mode="state", method=CEILING, **kw))
    names = [c.method for c in cfgs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"encoders={encoders!r} give the method names {names}; {dup} repeat — "
                         f"rename the run folders so every method has its own name")


@register("07_other_benchmarks")
def _other_benchmarks(p: dict[str, Any]) -> None:
    from spa_lite.embodied.diffusion import DPEvalConfig, get_dp_budget
    from spa_lite.embodied.kitchen_eval import KitchenEvalConfig
    from spa_lite.utils.device import DEVICES
    from spa_lite.utils.validate import check_choice, check_range

    # kitchen_configs' / run_dp_comparison's checks without loading the encoders
    check_choice("device", p["device"], DEVICES)
    check_range("n_boot", p["n_boot"], 1, integer=True)
    for k in ("blind", "ceiling"):
        if not isinstance(p[k], bool):
            raise ValueError(f"{k}={p[k]!r} must be a bool (True or False)")
    for k in ("encoders", "dp_encoders"):
        if isinstance(p[k], str) or not isinstance(p[k], list):
            raise ValueError(f"{k}={p[k]!r} must be a list of encoder specs")
    if not p["encoders"]:
        raise ValueError("encoders=[] must name at least one encoder")
    sized = {k: p[k] for k in ("tasks", "views", "episodes", "steps") if p[k]}
    for e in p["encoders"]:
        KitchenEvalConfig.from_budget(p["budget"], encoder=str(e), workers=p["workers"], **sized)
    b = get_dp_budget(p["dp_budget"])
    for e in p["dp_encoders"]:
        DPEvalConfig(encoder=str(e), **{**{k: v for k, v in b.config().items() if k not in ("epochs", "network")},
                                        **({"tasks": p["dp_tasks"]} if p["dp_tasks"] else {}), "workers": p["workers"]})


@register("05_paper_figures")
def _paper_figures(p: dict[str, Any]) -> None:
    from spa_lite.paper import derive, metrics
    from spa_lite.paper.tables import MAIN_METHODS
    from spa_lite.utils.validate import check_choice

    check_choice("std_convention", p["std_convention"], metrics.STD_CONVENTIONS)
    check_choice("ddof", p["ddof"], (0, 1))
    check_choice("tie", p["tie"], metrics.TIES)
    check_choice("missing", p["missing"], metrics.MISSING)
    check_choice("radar_normalize", p["radar_normalize"], ("max", "none"))
    check_choice("fig6_success", p["fig6_success"], ("printed", "recomputed"))
    derive.split_methods(p["radar_extra"], MAIN_METHODS)


@register("06_ablations")
def _ablations(p: dict[str, Any]) -> None:
    from spa_lite import ablations
    from spa_lite.utils.paths import repo_path

    # run_ablation's own validator (one for the CLI, the notebook and the sweep), before its first dataset
    plans = ablations.check_args(
        p["ablation"], p["steps"], p["scenes"], p["views"], p["size"], probe_epochs=p["probe_epochs"],
        probe_seeds=p["probe_seeds"], seed=p["seed"], embodied=p["embodied"], points=p["points"],
        baselines=p["baselines"], batch_size=p["batch_size"], probe_scenes=p["probe_scenes"],
        heldout_samples=p["heldout_samples"], embodied_options=p["embodied_options"], mixes=p.get("mixes") or None,
        instrument=p.get("instrument", "pose"), dense_options=p.get("dense_options") or None,
        controls=p.get("controls", False))[0]
    # the pre-training run folders (named by configuration, as run_ablation names them): the baselines
    # and e.g. mr0.50-CDS recur across ablations, and two processes training one folder would corrupt it
    runs = repo_path(p["runs_dir"])
    return [str(runs / f"{pl['point'].method}_{pl['key']}") for pl in plans]


__all__ = ["VALIDATORS", "Validator", "register", "validator_for", "check_notebook"]
