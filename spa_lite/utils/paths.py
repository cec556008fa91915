"""Paths: notebooks and CLIs take paths relative to the repository root."""
from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]


def repo_path(path: str | Path) -> Path:
    """``path`` itself when absolute, else the same path under the repository root."""
    p = Path(path)
    return p if p.is_absolute() else REPO_ROOT / p


# Encoder specs that name no file: kept as they are by encoder_spec.
NAMED_ENCODER_PREFIXES = ("random:", "control:", "zoo:")


def encoder_spec(spec: str | Path) -> str:
    """An encoder argument for the probe / feature maps / embodied code: ``random:…``, ``control:…`` and
    ``zoo:…`` as they are, a path (run folder, checkpoint) resolved under the repository root."""
    s = str(spec)
    return s if s.startswith(NAMED_ENCODER_PREFIXES) else str(repo_path(s))
