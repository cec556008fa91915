"""Parameter validation at the places user input enters (configs, CLIs, notebooks).

Each check raises ``ValueError`` naming the parameter, the value and what is allowed.
"""
from __future__ import annotations

from typing import Any, Iterable


def check_choice(name: str, value: Any, allowed: Iterable[Any]) -> Any:
    allowed = list(allowed)
    if value not in allowed:
        raise ValueError(f"{name}={value!r} is not allowed; choose one of {allowed}")
    return value


def check_range(name: str, value: Any, lo: float | None = None, hi: float | None = None, *,
                lo_inclusive: bool = True, hi_inclusive: bool = True, integer: bool = False) -> Any:
    if integer and (isinstance(value, bool) or not isinstance(value, int)):
        raise ValueError(f"{name}={value!r} must be an integer")
    if not integer and (isinstance(value, bool) or not isinstance(value, (int, float))):
        raise ValueError(f"{name}={value!r} must be a number")
    ok = True
    if lo is not None:
        ok &= value >= lo if lo_inclusive else value > lo
    if hi is not None:
        ok &= value <= hi if hi_inclusive else value < hi
    if not ok:
        lb = "[" if lo_inclusive else "("
        rb = "]" if hi_inclusive else ")"
        raise ValueError(f"{name}={value!r} is out of range; allowed: {lb}{'-inf' if lo is None else lo}, "
                         f"{'inf' if hi is None else hi}{rb}")
    return value
