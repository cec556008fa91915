"""A sweep's grid and its checks, all before the first point starts.

The grid: ``name=v1,v2`` assignments parsed into values (:func:`parse_assignments`), the
product of the swept values (:func:`grid_points`), a folder name per point (:func:`point_name`).

The checks: :func:`check_parameters` refuses *names* the notebook's ``parameters`` cell does
not declare. The validators refuse bad *values*: each takes one point's full parameter dict
(the notebook's defaults beneath, the sweep's ``--set`` and grid values on top) and calls the
library's own config / validation code for that notebook — the calls the notebook's first
cell makes, minus any work (no dataset built, no model or checkpoint loaded, no file read). A
bad value raises the library's ``ValueError``, which names the parameter, the value and what
is allowed. ``VALIDATORS`` maps a notebook's file stem (``01_pretrain``) to its check; a
notebook without one gets the name check only (add one with :func:`register`).
:func:`plan_sweep` runs all of it for every point.
"""
from __future__ import annotations

import ast
import itertools
import json
import os
import re
from pathlib import Path
from typing import Any, Callable, Iterable

# ----------------------------------------------------------------------------- the grid
def parse_value(text: str) -> Any:
    """A command-line value → Python: JSON where it parses (numbers, true/false, null, lists), else str."""
    low = text.strip()
    if low in ("True", "False"):
        return low == "True"
    if low == "None":
        return None
    try:
        return json.loads(low)
    except json.JSONDecodeError:
        return text


def parse_assignments(items: Iterable[str], multi: bool) -> dict[str, Any]:
    """``["a=1,2", "b=x"]`` → ``{"a": [1, 2], "b": ["x"]}`` (multi) or ``{"a": 1, "b": "x"}``.

    In multi mode values split at top-level commas; a JSON list value (``[..]``) counts as one.
    """
    out: dict[str, Any] = {}
    flag = "--grid" if multi else "--set"
    for item in items:
        if "=" not in item:
            raise ValueError(f"parameter assignment {item!r} must look like name=value")
        name, value = item.split("=", 1)
        name = name.strip()
        if not re.fullmatch(r"[A-Za-z_]\w*", name):
            raise ValueError(f"parameter name {name!r} is not a Python identifier")
        if name in out:  # the last one would silently win
            raise ValueError(f"{flag} {name} is given twice ({name}={out[name]!r} and {item!r}); allowed: one "
                             f"{flag} per parameter" + (", with every value in it: --grid "
                                                        f"{name}=a,b,c" if multi else ""))
        if multi:
            parts = _split_top_level(value)
            if not parts:
                raise ValueError(f"--grid {name} has no values")
            out[name] = [parse_value(p) for p in parts]
        else:
            out[name] = parse_value(value)
    return out


def _split_top_level(text: str) -> list[str]:
    parts, depth, cur = [], 0, ""
    for ch in text:
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    if cur:
        parts.append(cur)
    return [p for p in (s.strip() for s in parts) if p]


def point_name(point: dict[str, Any]) -> str:
    """A readable folder name for a grid point, e.g. ``mask_ratio=0.75__method=spa``."""
    if not point:
        return "default"
    bits = []
    for k in sorted(point):
        v = point[k]
        v = ",".join(map(str, v)) if isinstance(v, list) else str(v)
        bits.append(f"{k}={re.sub(r'[^A-Za-z0-9._,:-]+', '-', v)}")
    return "__".join(bits)


def grid_points(grid: dict[str, list]) -> list[dict[str, Any]]:
    keys = sorted(grid)
    return [dict(zip(keys, vals)) for vals in itertools.product(*(grid[k] for k in keys))]


# ----------------------------------------------------------------------------- names
def notebook_parameters(notebook: str | os.PathLike) -> dict[str, dict]:
    """The parameters of a notebook's ``parameters``-tagged cell, by name.

    Each entry has papermill's inspection keys (``name``, ``inferred_type_name``, ``default``
    as source text, ``help`` from the trailing comment). Parsed with :mod:`ast`, since
    papermill's line parser drops parameters whose comment holds a ``;`` or ``)``.
    """
    path = Path(notebook)
    if not path.is_file():
        raise ValueError(f"notebook={str(notebook)!r} does not exist")
    try:  # plain JSON (nbformat 4): nbformat itself takes seconds to import, before any check has run
        nb = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"notebook={str(notebook)!r} is not a notebook (not JSON: {e})") from None
    if not isinstance(nb, dict) or nb.get("nbformat", 0) < 4:
        import nbformat

        nb = nbformat.read(str(path), as_version=4)
    cell = next((c for c in nb.get("cells", []) if c.get("cell_type") == "code"
                 and "parameters" in c.get("metadata", {}).get("tags", [])), None)
    if cell is None:
        raise ValueError(f"notebook={str(notebook)!r} has no cell tagged 'parameters'")
    src = cell["source"] if isinstance(cell["source"], str) else "".join(cell["source"])
    try:
        tree = ast.parse(src)
    except SyntaxError as e:
        raise ValueError(f"notebook={str(notebook)!r}: its parameters cell does not parse ({e})") from None
    lines = src.splitlines()
    out: dict[str, dict] = {}
    for node in tree.body:
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and node.value is not None:
            name, kind = node.target.id, ast.get_source_segment(src, node.annotation)
        elif isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            name, kind = node.targets[0].id, "None"
        else:
            continue
        tail = lines[node.end_lineno - 1][node.end_col_offset:].strip()
        out[name] = {"name": name, "inferred_type_name": kind, "default": ast.get_source_segment(src, node.value),
                     "help": tail[1:].strip() if tail.startswith("#") else ""}
    if not out:
        raise ValueError(f"notebook={str(notebook)!r}: its parameters cell assigns no parameters")
    return out


def check_parameters(notebook: str | os.PathLike, names: Iterable[str]) -> None:
    """Refuse parameter names the notebook does not declare (papermill would only warn)."""
    known = notebook_parameters(notebook)
    unknown = sorted(set(names) - set(known))
    if unknown:
        raise ValueError(f"parameters {unknown} are not declared by {Path(notebook).name}; "
                         f"allowed: {sorted(known)}")


# ----------------------------------------------------------------------------- values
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


def notebook_defaults(notebook: str | os.PathLike) -> dict[str, Any]:
    """The ``parameters`` cell's values as Python objects (plain literals, as papermill needs)."""
    out = {}
    for name, info in notebook_parameters(notebook).items():
        try:
            out[name] = ast.literal_eval(info["default"])
        except (ValueError, SyntaxError):  # not a literal: left to the notebook itself
            pass
    return out


def validator_for(notebook: str | os.PathLike) -> Validator | None:
    return VALIDATORS.get(Path(notebook).stem)


_TYPES: dict[str, Callable[[Any], bool]] = {
    "int": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "float": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
    "str": lambda v: isinstance(v, str),
    "bool": lambda v: isinstance(v, bool),
    "list": lambda v: isinstance(v, list),
    "dict": lambda v: isinstance(v, dict),
}


def check_types(notebook: str | os.PathLike, params: dict[str, Any]) -> None:
    """Each value against the type its ``parameters`` cell declares (``poolings: list = [...]``), so that
    ``--set poolings=5`` is named here and not as "'int' object is not iterable" inside a library call,
    or only once the kernel runs. Annotations other than the plain types above are not checked."""
    declared = notebook_parameters(notebook)
    for name, value in params.items():
        kind = declared.get(name, {}).get("inferred_type_name", "None")
        ok = _TYPES.get(kind.split("[", 1)[0].strip())
        if ok is not None and not ok(value):
            example = {"list": "[a, b]", "dict": '{"k": v}', "bool": "true / false", "str": "text",
                       "int": "an integer", "float": "a number"}[kind.split("[", 1)[0].strip()]
            raise ValueError(f"{name}={value!r} must be a {kind} ({Path(notebook).name} declares {name}: {kind}, "
                             f"got a {type(value).__name__}); allowed: {example}")


def validate_point(notebook: str | os.PathLike, params: dict[str, Any],
                   defaults: dict[str, Any] | None = None) -> list[str]:
    """Check one point's values (``params`` over the notebook's defaults): each against its declared
    type (:func:`check_types`), then all with the notebook's validator.

    Returns the shared folders the point writes (see ``Validator``), sorted; [] when none or no validator.
    """
    check_types(notebook, params)
    fn = validator_for(notebook)
    if fn is None:
        return []
    full = {**(notebook_defaults(notebook) if defaults is None else defaults), **params}
    try:
        return sorted(fn(full) or [])
    except KeyError as e:  # the notebook no longer declares a parameter its validator reads
        raise ValueError(f"the validator of {Path(notebook).name} reads parameter {e.args[0]!r}, which the "
                         f"notebook does not declare; update spa_lite.sweep_validate") from None
    except TypeError as e:  # e.g. a list where the library expects a number
        raise ValueError(f"a parameter of {Path(notebook).name} has the wrong type: {e}") from None


# ----------------------------------------------------------------------------- every point
def _with_folder(value: Any, folder: Path) -> Any:
    """``{out_dir}`` in a fixed parameter's text → the point's folder (e.g. ``fig_dir={out_dir}/figures``)."""
    if isinstance(value, str):
        return value.replace("{out_dir}", str(folder))
    if isinstance(value, list):
        return [_with_folder(v, folder) for v in value]
    if isinstance(value, dict):
        return {k: _with_folder(v, folder) for k, v in value.items()}
    return value


def plan_sweep(notebook: str | os.PathLike, grid: dict[str, list], out: str | os.PathLike,
               base: dict[str, Any] | None = None) -> list[dict]:
    """Validate every point (names, then values) and return one record per point; runs nothing.

    ``{out_dir}`` in a ``base`` value stands for the point's folder. A record's ``shared`` lists the
    folders outside its own that the point writes and others may too.
    """
    base = dict(base or {})
    for k, v in grid.items():
        if not isinstance(v, list) or not v:
            raise ValueError(f"grid[{k!r}]={v!r} must be a non-empty list of values")
    check_parameters(notebook, set(base) | set(grid) | {"out_dir"})
    points = grid_points(grid)
    names = [point_name(p) for p in points]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"grid={grid!r} gives points with the same folder name {dup}; allowed: values that "
                         f"differ after replacing characters outside [A-Za-z0-9._,:-] by '-'")
    defaults = notebook_defaults(notebook) if validator_for(notebook) else None
    out = Path(out)
    records, errors = [], []
    for name, point in zip(names, points):
        params = {**_with_folder(base, out / name), **point, "out_dir": str(out / name)}
        rec = {"name": name, "params": params, "folder": str(out / name), "status": "pending"}
        try:
            shared = validate_point(notebook, params, defaults)
        except ValueError as e:
            errors.append(f"grid point {name!r}: {e}")
        else:
            if shared:
                rec["shared"] = shared
        records.append(rec)
    if errors:
        more = f" (and {len(errors) - 3} more points)" if len(errors) > 3 else ""
        raise ValueError("; ".join(errors[:3]) + more)
    return records



# ----------------------------------------------------------------------------- the kit's notebooks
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
