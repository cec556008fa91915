"""One consistency check's record: a printed number of the paper and its recomputations
(:mod:`spa_lite.paper.consistency` evaluates them, :mod:`spa_lite.paper.checks` builds them)."""
from __future__ import annotations

from dataclasses import dataclass, field

Key = tuple  # (table, quantity, method, cell): one printed number, as the report names it


@dataclass
class Check:
    """One printed number and its recomputations under candidate conventions."""

    table: str  # source label, e.g. tab:main-comparison
    quantity: str  # what is printed: mean / std / mean_sr / mean_rank / mark / claim ...
    method: str
    cell: str  # row of the table (benchmark/suite, task, claim)
    printed: float | str  # the printed value (a mark is a string)
    decimals: int | None  # printed digits after the point (None for marks and counts compared exactly)
    candidates: dict = field(default_factory=dict)  # convention → value or (value, input_tol)
    default: str = ""  # the default convention (a key of candidates)
    note: str = ""
    inputs: dict = field(default_factory=dict)  # convention → keys of the printed cells it reads
    quotes: tuple = ()  # keys of other printed numbers the checked statement itself quotes
    finest: tuple = ()  # input keys of a checked kind that have no check: the paper prints nothing finer

    @property
    def key(self) -> Key:
        return (self.table, self.quantity, self.method, self.cell)


def decimals_of(text: str) -> int:
    """Digits after the decimal point of a printed number (``'4.0'`` → 1)."""
    t = str(text).split("±")[0].strip()
    return len(t.split(".")[1]) if "." in t else 0


__all__ = ["Key", "Check", "decimals_of"]
