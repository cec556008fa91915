"""papermill sweeps: run one notebook for every point of a parameter grid.

Each point gets its own folder ``<out>/<point-name>/`` holding the executed notebook
(``notebook.ipynb``), ``params.json`` and a ``DONE`` marker written last (atomically).
A rerun skips finished points and re-executes unfinished ones, so an interrupted sweep
resumes; the notebooks' own caches (datasets, run folders, probe seeds) make a re-executed
point cheap where it had got far.

    python -m spa_lite.sweep notebooks/01_pretrain.ipynb \
        --grid mask_ratio=0.0,0.25,0.5,0.75 --set steps=2000 --out results/sweeps/mask_ratio
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import re
import sys
from pathlib import Path
from typing import Any, Iterable

from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_json, read_json

KERNEL = "spa-lite"


def notebook_parameters(notebook: str | os.PathLike) -> dict[str, dict]:
    """The parameters of a notebook's ``parameters``-tagged cell (papermill's inspection)."""
    import papermill as pm

    path = Path(notebook)
    if not path.is_file():
        raise ValueError(f"notebook={str(notebook)!r} does not exist")
    params = pm.inspect_notebook(str(path))
    if not params:
        raise ValueError(f"notebook={str(notebook)!r} has no cell tagged 'parameters'")
    return params


def check_parameters(notebook: str | os.PathLike, names: Iterable[str]) -> None:
    """Refuse parameter names the notebook does not declare (papermill would only warn)."""
    known = notebook_parameters(notebook)
    unknown = sorted(set(names) - set(known))
    if unknown:
        raise ValueError(f"parameters {unknown} are not declared by {Path(notebook).name}; "
                         f"allowed: {sorted(known)}")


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
    for item in items:
        if "=" not in item:
            raise ValueError(f"parameter assignment {item!r} must look like name=value")
        name, value = item.split("=", 1)
        name = name.strip()
        if not re.fullmatch(r"[A-Za-z_]\w*", name):
            raise ValueError(f"parameter name {name!r} is not a Python identifier")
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


def execute_point(notebook: str | os.PathLike, params: dict[str, Any], folder: str | os.PathLike,
                  kernel: str = KERNEL, progress: bool = True) -> str:
    """Execute ``notebook`` once with ``params`` (``out_dir`` = ``folder``) unless already done.

    Returns "skipped" when ``folder/DONE`` records the same parameters, else "done" after a
    successful execution. A failing execution raises and leaves no DONE marker (the
    executed notebook, with the error in it, stays in the folder for reading).
    """
    import papermill as pm

    folder = Path(folder)
    params = {**params, "out_dir": str(folder)}
    done = folder / "DONE"
    if done.is_file() and read_json(done).get("params") == params:
        return "skipped"
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_json(folder / "params.json", {"notebook": str(notebook), "params": params})
    pm.execute_notebook(str(notebook), str(folder / "notebook.ipynb"), parameters=params,
                        kernel_name=kernel, progress_bar=progress, cwd=str(Path(notebook).parent))
    atomic_write_json(done, {"params": params, "environment": environment_info()})
    return "done"


def run_sweep(notebook: str | os.PathLike, grid: dict[str, list], out: str | os.PathLike,
              base: dict[str, Any] | None = None, kernel: str = KERNEL, progress: bool = True) -> list[dict]:
    """Execute ``notebook`` for every grid point (``base`` parameters beneath, the point on top).

    Each point's ``out_dir`` parameter is set to its own folder. Returns one record per point
    (``name``, ``params``, ``folder``, ``status`` in {"done", "skipped"}); see
    :func:`execute_point` for resume and failure behaviour.
    """
    base = dict(base or {})
    for k, v in grid.items():
        if not isinstance(v, list) or not v:
            raise ValueError(f"grid[{k!r}]={v!r} must be a non-empty list of values")
    check_parameters(notebook, set(base) | set(grid) | {"out_dir"})
    out = Path(out)
    records = []
    points = grid_points(grid)
    for i, point in enumerate(points):
        name = point_name(point)
        folder = out / name
        if progress:
            print(f"[sweep {i + 1}/{len(points)}] {name}", file=sys.stderr, flush=True)
        status = execute_point(notebook, {**base, **point}, folder, kernel=kernel, progress=progress)
        records.append({"name": name, "params": {**base, **point, "out_dir": str(folder)},
                        "folder": str(folder), "status": status})
    atomic_write_json(out / "sweep.json", {"notebook": str(notebook), "grid": grid, "base": base,
                                           "points": records})
    return records


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m spa_lite.sweep", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("notebook", help="the notebook to execute (its parameters cell is checked)")
    ap.add_argument("--grid", action="append", default=[], metavar="NAME=V1,V2,...",
                    help="a swept parameter and its values (repeatable; the grid is the product)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a fixed parameter for every point (repeatable)")
    ap.add_argument("--out", required=True, help="sweep folder; one sub-folder per point")
    ap.add_argument("--kernel", default=KERNEL, help=f"Jupyter kernel (default {KERNEL})")
    args = ap.parse_args(argv)
    try:
        records = run_sweep(args.notebook, parse_assignments(args.grid, multi=True), args.out,
                            base=parse_assignments(args.set, multi=False), kernel=args.kernel)
    except ValueError as e:
        ap.error(str(e))
    for r in records:
        print(f"{r['status']:8s} {r['folder']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
