"""GitHub pipe tables from data frames, for the generated results documents (pandas' ``to_markdown``
needs tabulate, which the kit does not pin)."""
from __future__ import annotations

from typing import Any

import pandas as pd


def _cell(v: Any) -> str:
    if isinstance(v, float):
        v = f"{v:.4g}"
    return str(v).replace("|", "\\|").replace("\n", " ")


def md_table(df: pd.DataFrame, index: bool = True) -> str:
    """A GitHub pipe table (pandas' to_markdown needs tabulate, which the kit does not pin)."""
    if index:
        df = df.reset_index()
    cols = [str(c) for c in df.columns]
    lines = ["| " + " | ".join(map(_cell, cols)) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    lines += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines)


__all__ = ["md_table"]
