"""A sweep's grid and its checks, all before the first point starts.

The grid: ``name=v1,v2`` assignments parsed into values (:func:`parse_assignments`), the
product of the swept values (:func:`grid_points`), a folder name per point (:func:`point_name`).

The checks: :func:`check_parameters` refuses *names* the notebook's ``parameters`` cell does
not declare; :func:`check_types` refuses a value of another type than the cell declares; the
notebook's own validator (:mod:`spa_lite.notebook_checks`, the one its first cell calls)
refuses bad *values*. A notebook without a validator gets the name and type checks only.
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

from spa_lite.notebook_checks import VALIDATORS, check_notebook, register, validator_for  # noqa: F401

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


def notebook_defaults(notebook: str | os.PathLike) -> dict[str, Any]:
    """The ``parameters`` cell's values as Python objects (plain literals, as papermill needs)."""
    out = {}
    for name, info in notebook_parameters(notebook).items():
        try:
            out[name] = ast.literal_eval(info["default"])
        except (ValueError, SyntaxError):  # not a literal: left to the notebook itself
            pass
    return out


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
    if validator_for(notebook) is None:
        return []
    full = {**(notebook_defaults(notebook) if defaults is None else defaults), **params}
    return check_notebook(Path(notebook).stem, full)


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


__all__ = ["parse_value", "parse_assignments", "point_name", "grid_points", "notebook_parameters",
           "check_parameters", "notebook_defaults", "check_types", "validate_point", "plan_sweep", "VALIDATORS",
           "register", "validator_for"]
