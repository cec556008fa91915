"""Every embodied suite of the kit, in one registry: a name → the module that describes it.

A suite module has either

- ``suite()`` returning a :class:`~spa_lite.embodied.suites.base.Suite` (env, expert and demos, proprioception,
  score rule, horizons, budgets): the CortexBench behaviour-cloning engine (:mod:`spa_lite.embodied.cortexbench_eval`)
  then trains, rolls out, scores, resumes and compares it with its state ceiling (DMControl, Adroit, TriFinger); or
- ``engine()`` returning an :class:`~spa_lite.embodied.suites.base.Engine`: a suite with its own preparation
  around the one resumable loop (:func:`spa_lite.embodied.engine.run_units`) — Meta-World (VC-1's protocol; its
  committed records' identity is its config's), Franka Kitchen (R3M's protocol over task × view units) — or its
  own trainer (Meta-World with the diffusion policy).

Adding a suite is one module here and one line in :data:`REGISTRY`; ``spa-lite eval NAME`` (one config tree, the
same flags for every suite) then runs it. :func:`register` adds one at run time (a test's toy suite, or a user's).
"""
from __future__ import annotations

import importlib
from typing import Callable

from spa_lite.embodied.suites.base import Engine, Suite, SuiteBudget
from spa_lite.utils.validate import check_choice

# name → the module that describes it (imported on first use; a module imports its simulator only when called)
REGISTRY: dict[str, str] = {
    "metaworld": "spa_lite.embodied.suites.metaworld",
    "dmc": "spa_lite.embodied.suites.dmc",
    "adroit": "spa_lite.embodied.suites.adroit",
    "trifinger": "spa_lite.embodied.suites.trifinger",
    "kitchen": "spa_lite.embodied.suites.kitchen",
    "diffusion": "spa_lite.embodied.suites.diffusion",
}
_REGISTERED: dict[str, Callable[[], Suite | Engine]] = {}


def suite_names() -> tuple[str, ...]:
    """Every suite: the shipped ones, then those registered at run time."""
    return tuple(REGISTRY) + tuple(n for n in _REGISTERED if n not in REGISTRY)


def _own_engine(name: str) -> bool:
    if name in _REGISTERED:
        return False  # decided by what the factory returns (get_engine / get_suite look)
    return hasattr(importlib.import_module(REGISTRY[name]), "engine")


def cortexbench_names() -> tuple[str, ...]:
    """The suites the CortexBench engine runs (those whose module has ``suite()``)."""
    shipped = tuple(n for n in REGISTRY if not _own_engine(n))
    return shipped + tuple(n for n, f in _REGISTERED.items() if n not in REGISTRY and isinstance(f(), Suite))


def register(name: str, factory: Callable[[], Suite | Engine]) -> None:
    """Add (or replace) a suite built by ``factory`` (a :class:`Suite` for the CortexBench engine, or an
    :class:`Engine` of its own) at run time; the shipped names cannot be replaced."""
    if name in REGISTRY:
        raise ValueError(f"suite={name!r} is a shipped suite; allowed: a new name")
    _REGISTERED[name] = factory


def unregister(name: str) -> None:
    _REGISTERED.pop(name, None)


def _built(name: str) -> Suite | Engine:
    check_choice("suite", name, suite_names())
    if name in _REGISTERED:
        return _REGISTERED[name]()
    module = importlib.import_module(REGISTRY[name])
    return module.engine() if hasattr(module, "engine") else module.suite()


def describe(name: str) -> str:
    """One line on a suite, without building it (no simulator is imported): its module's first docstring line."""
    check_choice("suite", name, suite_names())
    source = _REGISTERED[name] if name in _REGISTERED else importlib.import_module(REGISTRY[name])
    return (source.__doc__ or f"the {name} suite").strip().splitlines()[0]


def get_suite(name: str) -> Suite:
    """The :class:`Suite` of a suite the CortexBench engine runs; a suite with its own engine is refused, naming it."""
    if name not in suite_names():
        check_choice("suite", name, cortexbench_names())
    built = _built(name)
    if not isinstance(built, Suite):
        raise ValueError(f"suite={name!r} runs its own engine ({built.engine}), not the CortexBench one; allowed: "
                         f"{', '.join(cortexbench_names())}")
    return built


def get_engine(name: str) -> Engine:
    """How ``spa-lite eval`` runs any suite: its own :class:`Engine`, or the CortexBench engine's for a
    :class:`Suite`."""
    built = _built(name)
    if isinstance(built, Engine):
        return built
    from spa_lite.embodied import cortexbench_eval  # the engine imports this registry: loaded on call

    return cortexbench_eval.engine(name)


__all__ = ["REGISTRY", "Suite", "SuiteBudget", "Engine", "get_suite", "get_engine", "register", "unregister",
           "suite_names", "cortexbench_names", "describe"]
