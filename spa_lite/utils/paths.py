"""Paths: notebooks and CLIs take paths relative to the repository root."""
from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]


def repo_path(path: str | Path) -> Path:
    """``path`` itself when absolute, else the same path under the repository root."""
    p = Path(path)
    return p if p.is_absolute() else REPO_ROOT / p
