"""``spa-lite eval SUITE``: every embodied suite behind one config tree and the same flags (tyro; issue 28).

    spa-lite eval metaworld --encoder random:tiny --encoder zoo:mae-tiny-5k --readout grid:2 --budget default
    spa-lite eval dmc --encoder zoo:spa-tiny-maeinit-2k --budget smoke --out results/dmc_smoke
    spa-lite eval kitchen --help        # every flag with its default

A suite is a subcommand; its flags are the same everywhere: the encoders (``--encoder``, repeated), the readout,
the named budget, the output folder, and the budget's sizes (``--tasks``, ``--demos``, ``--episodes``,
``--seeds``, ``--epochs``, ``--eval-every``, ``--score``, ``--horizon``, ``--size``, ``--history``), each None
meaning "the budget's". A size a suite's protocol does not have (Franka Kitchen counts BC steps, not epochs) is
refused naming the flag, the suite and what it has. Every run writes the suite's own comparison folder (resumable),
and the table printed at the end is read back from it (:func:`spa_lite.results_doc.read_comparison`), the same for
every suite. The older per-suite commands (``spa-lite embodied``, ``dmc``, ``adroit``, ``trifinger``, ``kitchen``,
``diffusion``) stay and run the same code.
"""
from __future__ import annotations

import dataclasses
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

from spa_lite.embodied.cli_flags import ReadoutFlags, RunFlags, SizeFlags
from spa_lite.embodied.suites import Engine, describe, get_engine, suite_names

SIZES = ("tasks", "demos", "episodes", "seeds", "epochs", "eval_every", "score", "horizon", "size", "history")


@dataclass
class EvalArgs(RunFlags, SizeFlags, ReadoutFlags):
    """Evaluate frozen encoders on one embodied suite, beside its controls and state ceiling (the shared embodied
    flags, :mod:`spa_lite.embodied.cli_flags`, and the sizes some suites lack)."""

    encoder: tuple[str, ...] = ()
    """encoder spec (run folder, zoo:NAME, timm:NAME, random:PRESET, control:pixels8, ...); repeat for several;
    none given: random:tiny"""
    out: str | None = None
    """output folder (default results/eval/SUITE/BUDGET)"""
    epochs: int | None = None
    """BC epochs (unset: the budget's)"""
    eval_every: int | None = None
    """evaluate every N epochs, 0 = after the last only (unset: the budget's)"""
    score: Literal["last", "max"] | None = None
    """last epoch, or the running maximum over periodic evaluations (unset: the budget's)"""
    history: int | None = None
    """frames fused per policy input (unset: the protocol's)"""
    ceiling: bool = True
    """evaluate the privileged-state policy (the ceiling) beside the encoders"""
    quiet: bool = False
    """no progress bars"""


def adapters() -> dict[str, Engine]:
    """Every suite ``spa-lite eval`` runs, from the one registry (:mod:`spa_lite.embodied.suites`): Meta-World,
    the CortexBench suites, Kitchen, the diffusion policy, and any registered at run time."""
    return {name: get_engine(name) for name in suite_names()}


def sizes_for(suite: str, args: EvalArgs) -> dict:
    """The sizes given on the command line, checked against what ``suite``'s protocol has."""
    cls = get_engine(suite).config()
    fields = {f.name for f in dataclasses.fields(cls)}
    given = {k: getattr(args, k) for k in SIZES if getattr(args, k) is not None}
    for k in given:
        if k not in fields:
            have = [s for s in SIZES if s in fields]
            raise ValueError(f"--{k.replace('_', '-')}={given[k]!r} is not a size of suite {suite!r}; allowed: "
                             f"{', '.join('--' + s.replace('_', '-') for s in have)}")
    return given


def run(suite: str, args: EvalArgs) -> Path:
    """Run one suite's comparison from ``args``; returns its output folder."""
    from spa_lite.embodied.controls import readout_specs
    from spa_lite.utils.validate import check_choice, check_out_dir

    check_choice("suite", suite, suite_names())
    kw = sizes_for(suite, args)
    out = Path(args.out or f"results/eval/{suite}/{args.budget}")
    check_out_dir("out", str(out))
    encoders = readout_specs(list(args.encoder) or ["random:tiny"], args.readout)
    get_engine(suite).compare(encoders, out, args.budget, args.ceiling, args.demo_root, not args.quiet,
                              workers=args.workers, device=args.device, **kw)
    return out


def _print_table(out: Path) -> None:
    from spa_lite.results_doc import comparison_frame, read_comparison

    try:
        cmp = read_comparison(out)
    except (ValueError, FileNotFoundError):
        return
    print(comparison_frame(cmp).to_string(index=False))


def _tree():
    """The config tree: one :class:`EvalArgs` subcommand per suite, and tyro's settings for it."""
    import tyro

    names = suite_names()  # nothing built: the help lines are the modules' docstrings
    tree = tyro.extras.subcommand_type_from_defaults({n: EvalArgs() for n in names},
                                                     descriptions={n: describe(n) for n in names})
    return names, Annotated[tree, tyro.conf.arg(name="")], (tyro.conf.UseAppendAction, tyro.conf.OmitArgPrefixes)


def parse(argv: list[str]) -> tuple[str, EvalArgs]:
    """``(suite, args)`` of a command line; a usage error raises SystemExit with tyro's message on stderr."""
    import tyro

    names, tree, config = _tree()
    args = tyro.cli(tree, args=argv, prog="spa-lite eval", config=config)
    return next(a for a in argv if a in names), args


def main(argv: list[str] | None = None) -> int:
    from spa_lite.utils.tyro_cli import parse_cli

    os.environ.setdefault("MUJOCO_GL", "egl")
    argv = list(sys.argv[1:] if argv is None else argv)
    names, tree, config = _tree()
    args, code = parse_cli(tree, argv, prog="spa-lite eval", config=config)
    if args is None:
        return code
    suite = next(a for a in argv if a in names)
    try:
        out = run(suite, args)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr, flush=True)
        return 2
    _print_table(out)
    print(out)
    return 0


__all__ = ["EvalArgs", "adapters", "sizes_for", "parse", "run", "main", "SIZES"]

if __name__ == "__main__":
    raise SystemExit(main())
