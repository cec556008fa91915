"""One way to parse a tool's config tree with tyro (issue 28): usage errors as one ``error: ...`` line."""
from __future__ import annotations

import contextlib
import io
import re
import sys
from typing import Any


def one_line(boxed: str) -> str:
    """tyro's framed error message as one line (frame and the closing help pointer dropped)."""
    text = re.sub(r"[│╭╮╰╯─]+", " ", boxed)
    text = re.split(r"For full helptext", text)[0]
    return re.sub(r"\s+", " ", text).strip()


def parse_cli(type_: Any, argv: list[str] | None, prog: str, description: str | None = None,
              config: tuple = ()) -> tuple[Any, int | None]:
    """``(args, None)`` parsed by tyro, or ``(None, exit code)`` when the command line is refused (the error
    printed as one line on stderr) or ``--help`` was asked (the help printed, code 0)."""
    import tyro

    argv = list(sys.argv[1:] if argv is None else argv)
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            return tyro.cli(type_, args=argv, prog=prog, description=description, config=config), None
    except SystemExit as e:
        if err.getvalue().strip():
            print(f"error: {one_line(err.getvalue())}", file=sys.stderr)
        return None, e.code if isinstance(e.code, int) else 2


__all__ = ["one_line", "parse_cli"]
