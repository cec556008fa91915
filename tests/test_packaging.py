"""pyproject.toml declares what the package imports, environment.txt's pins satisfy it, and the
``spa-lite`` console command reaches every tool."""
from __future__ import annotations

import ast
import importlib
import importlib.metadata as md
import re
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.version import Version

from spa_lite import cli

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
# Declared although nothing in spa_lite imports it, and why.
NOT_IMPORTED = {"ipykernel": "the notebooks' kernel, which sweeps and the study execute",
                "nbval": "pytest plugin", "pytest-timeout": "pytest plugin", "pytest": "test runner",
                "jupyterlab": "the notebook front end", "ninja": "the C++ build tool of spa_lite.kernels",
                "packaging": "tests/test_packaging.py"}
# Imported inside try/except ImportError with a built-in fallback, so neither declared nor pinned.
FALLBACK = {"markdown": "spa_lite.study_report.markdown_to_html has its own converter"}
# Modules that importlib.metadata cannot map to their distribution: the `pin` wheel installs `pinocchio` under
# cmeel.prefix (a .pth entry), outside the site-packages records packages_distributions reads.
UNMAPPED = {"pinocchio": "pin"}


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _declared() -> dict[str, Requirement]:
    reqs = [Requirement(r) for r in PYPROJECT["dependencies"]]
    reqs += [Requirement(r) for group in PYPROJECT["optional-dependencies"].values() for r in group]
    return {_norm(r.name): r for r in reqs}


def _imports() -> tuple[set[str], set[str]]:
    """Top-level third-party modules spa_lite imports: (required, optional = inside try/except ImportError)."""
    required, optional = set(), set()
    for f in (ROOT / "spa_lite").rglob("*.py"):
        tree = ast.parse(f.read_text())
        guarded = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Try) and any(
                    isinstance(h.type, ast.Name) and h.type.id in ("ImportError", "ModuleNotFoundError")
                    for h in node.handlers):
                guarded |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for top in {n.split(".")[0] for n in names} - set(sys.stdlib_module_names) - {"spa_lite"}:
                (optional if id(node) in guarded else required).add(top)
    return required, optional - required


def test_every_import_is_declared_and_every_declaration_is_used():
    required, optional = _imports()
    dists = md.packages_distributions()
    declared = _declared()
    core = {_norm(Requirement(r).name) for r in PYPROJECT["dependencies"]}
    used = set()
    assert not required & set(FALLBACK), "an import with a fallback must stay guarded"
    for mod in sorted(required | (optional - set(FALLBACK))):
        owners = {_norm(d) for d in dists.get(mod, [])} or ({UNMAPPED[mod]} if mod in UNMAPPED else set())
        assert owners, f"spa_lite imports {mod!r} but no installed distribution provides it"
        hit = owners & set(declared)
        assert hit, f"spa_lite imports {mod!r} (from {sorted(owners)}) but pyproject.toml does not declare it"
        if mod in required and not (owners & core):
            # an unguarded import of an optional extra must at least be inside a function (lazy)
            # timm: imported inside functions only, after spa_lite.model.timm_compat.import_timm (which names
            # the missing install); the external encoder families need it, the kit's own ViT does not
            assert mod in {"submitit", "timm"}, f"{mod!r} is imported unguarded but only declared as an optional extra"
        used |= hit
    unused = set(declared) - used - {_norm(k) for k in NOT_IMPORTED}
    assert not unused, f"pyproject.toml declares {sorted(unused)} but nothing in spa_lite imports them"


def test_environment_pins_satisfy_the_declared_ranges():
    pins = {}
    lines = (ROOT / "environment.txt").read_text().splitlines()
    lines += (ROOT / "environment-nodeps.txt").read_text().splitlines()  # installed with --no-deps (timm)
    for line in lines:
        line = line.split("#")[0].strip()
        if line:
            req = Requirement(line)
            (spec,) = req.specifier
            assert spec.operator == "==", f"environment.txt must pin exact versions: {line!r}"
            pins[_norm(req.name)] = Version(spec.version)
    for name, req in _declared().items():
        assert name in pins, f"{name} is declared in pyproject.toml but not pinned in environment.txt"
        assert req.specifier.contains(pins[name], prereleases=True), \
            f"environment.txt pins {name}=={pins[name]}, outside pyproject.toml's {req.specifier}"
    # a CUDA build of the pinned torch satisfies the requirement (local version labels are ignored)
    assert Requirement([r for r in PYPROJECT["dependencies"] if r.startswith("torch")][0]).specifier.contains(
        Version("2.13.0+cu128"))


def test_console_script_points_at_the_dispatcher():
    assert PYPROJECT["scripts"] == {"spa-lite": "spa_lite.cli:main"}


def test_cli_lists_and_reaches_every_tool(capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    for name, (module, _) in cli.COMMANDS.items():
        assert name in out
        assert callable(importlib.import_module(module).main), f"{module} has no main(argv)"
    assert cli.main([]) == 2  # no command: usage, non-zero
    assert cli.main(["nope"]) == 2
    assert "unknown command 'nope'; allowed: data, pretrain" in capsys.readouterr().err
    # arguments reach the tool unchanged: its own parser answers --help (exit status 0)
    assert cli.main(["data", "--help"]) == 0 and "build" in capsys.readouterr().out
    # and its return code comes back (zoo list: the shipped encoders)
    assert cli.main(["zoo", "list"]) == 0 and "spa-tiny-1k" in capsys.readouterr().out
