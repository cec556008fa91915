"""The flags every embodied evaluation CLI shares, declared once (issue 28).

``spa-lite eval SUITE`` (:class:`spa_lite.embodied.eval_cli.EvalArgs`), ``spa-lite embodied``
(:class:`spa_lite.embodied.__main__.EmbodiedCLIArgs`), the CortexBench suite CLIs
(:class:`spa_lite.embodied.cortexbench_eval.SuiteCLIArgs`), Franka Kitchen
(:class:`spa_lite.embodied.kitchen_eval.KitchenCLIArgs`) and the diffusion policy
(:class:`spa_lite.embodied.diffusion.DPCLIArgs`) extend these three dataclasses, so a shared flag has one name, one
type, one default and one help text everywhere. Each tool adds what only it has (its encoder flag, its output
default, Kitchen's views and steps, Meta-World's camera and proprio, the BC epoch schedule and score rule, whose
types and defaults differ between tools) and may re-declare a default that differs (the diffusion policy rolls out
in one process). Parsed by tyro with :func:`cli_config`.
"""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from typing import Any, Callable

DEMO_ROOT = "data/demos"  # the demonstration cache of every suite (each suite's own DEMO_ROOT says the same)


@dataclass
class ReadoutFlags:
    """What the policy reads and at which named budget."""

    readout: str = "cls"
    """what the policy reads from each encoder: cls | mean | grid:K, as the suffix ENCODER@READOUT; controls keep
    their feature"""
    budget: str = "default"
    """named budget: smoke | default | paper"""


@dataclass
class SizeFlags:
    """The budget's sizes every suite has; each left unset is the budget's."""

    tasks: str | None = None
    """comma-separated tasks of the suite (unset: the budget's)"""
    demos: int | None = None
    """expert demonstrations per task (unset: the budget's)"""
    episodes: int | None = None
    """evaluation episodes per (task, seed) (unset: the budget's)"""
    seeds: str | None = None
    """training seeds, comma-separated (unset: the budget's)"""
    horizon: int | None = None
    """policy steps per episode (unset: the budget's)"""
    size: int | None = None
    """render size in px (unset: the encoder's img_size)"""


@dataclass
class RunFlags:
    """Where the work runs and where demos are cached."""

    workers: int = 2
    """rollout processes"""
    device: str = "auto"
    """auto (cuda when available) | cpu | cuda: where the frozen encoder and the policy run"""
    demo_root: str = DEMO_ROOT
    """demonstration cache folder"""


SHARED_FLAGS = ("readout", "budget", "tasks", "demos", "episodes", "seeds", "horizon", "size", "workers", "device",
                "demo_root")


def cli_config(*extra) -> tuple:
    """tyro's config for every embodied CLI: boolean flags as plain ``--flag`` (no ``--no-flag`` pairs), plus
    ``extra`` markers (``spa-lite embodied`` and ``spa-lite eval`` repeat ``--encoder``: ``UseAppendAction``)."""
    import tyro

    return (tyro.conf.FlagCreatePairsOff, *extra)


def run_cli(type_, argv, prog: str, description: str, body: Callable[[Any], int | None], extra: tuple = ()) -> int:
    """One embodied CLI: ``argv`` parsed into ``type_`` (tyro, :func:`cli_config` with ``extra``), then
    ``body(args)`` → the exit code (None: 0). A refused command line, or a ValueError / FileNotFoundError from the
    body, is one ``error: ...`` line on stderr and status 2. ``MUJOCO_GL`` defaults to ``egl`` (headless)."""
    from spa_lite.utils.tyro_cli import parse_cli

    os.environ.setdefault("MUJOCO_GL", "egl")
    a, code = parse_cli(type_, argv, prog=prog, description=description, config=cli_config(*extra))
    if a is None:
        return code
    try:
        return body(a) or 0
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr, flush=True)
        return 2


def given(args, names) -> dict:
    """The flags of ``names`` that were given (not None): the sizes that override a budget's."""
    return {k: getattr(args, k) for k in names if getattr(args, k) is not None}


def out_dir(args, default: str) -> str:
    """``--out``, or ``default`` when unset; checked to be a writable folder path before any work."""
    from spa_lite.utils.validate import check_out_dir

    out = args.out if args.out is not None else default
    check_out_dir("out", out)
    return out


__all__ = ["DEMO_ROOT", "ReadoutFlags", "SizeFlags", "RunFlags", "SHARED_FLAGS", "cli_config", "run_cli", "given",
           "out_dir"]
