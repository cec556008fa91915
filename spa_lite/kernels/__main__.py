"""``python -m spa_lite.kernels build|info``: compile the fused CPU kernels (``make setup`` runs it).

A failed build does not fail the set-up: the kit then runs on the PyTorch paths, and ``info``
says why.
"""
from __future__ import annotations

import argparse
import sys

from spa_lite import kernels


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m spa_lite.kernels", description=__doc__)
    ap.add_argument("command", choices=["build", "info"])
    ap.add_argument("--verbose", action="store_true")
    ap.add_argument("--strict", action="store_true", help="exit 1 when the build fails")
    args = ap.parse_args(argv)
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
