"""``python -m spa_lite.kernels build|info``: compile the fused CPU kernels (``make setup`` runs it).

A failed build does not fail the set-up: the kit then runs on the PyTorch paths, and ``info``
says why.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Literal

import tyro

from spa_lite import kernels


@dataclass
class KernelArgs:
    """Build the fused CPU kernels, or say which implementation is in use."""

    command: tyro.conf.Positional[Literal["build", "info"]]
    """build: compile (or reuse) the kernels; info: the mode, whether they load, and why not"""
    verbose: bool = False
    """show the compiler's output"""
    strict: bool = False
    """exit 1 when the build fails (default: report and fall back to the PyTorch paths)"""


def main(argv: list[str] | None = None) -> int:
    from spa_lite.utils.tyro_cli import parse_cli

    args, code = parse_cli(KernelArgs, argv, prog="python -m spa_lite.kernels", description=__doc__)
    if args is None:
        return code
    if args.command == "build":
        try:
            path = kernels.build(verbose=args.verbose)
        except Exception as e:  # noqa: BLE001 - any compiler / loader failure: report and fall back
            print(f"spa_lite.kernels: build failed ({type(e).__name__}: {str(e)[-2000:]}); "
                  f"the PyTorch paths will be used", file=sys.stderr)
            return 1 if args.strict else 0
        print(f"spa_lite.kernels: {path}")
        return 0
    ok = kernels.available()
    print(f"mode={kernels.mode()} available={ok} library={kernels.library_path()}"
          + ("" if ok else f" reason={kernels.unavailable_reason()}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
