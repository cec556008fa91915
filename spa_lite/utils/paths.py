"""Paths: notebooks and CLIs take paths relative to the repository root."""
from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]

# The repository's committed figures, and the variable that redirects them: with
# ``SPA_LITE_FIGURES_ROOT`` set (``make test`` sets it for the notebook run), a figure whose path
# lies under ``<repo>/figures`` is written under that folder instead (sub-folders kept), so running
# the notebooks leaves the committed figures as they are. A relative value starts at the repository root.
FIGURES_DIR = REPO_ROOT / "figures"
FIGURES_ROOT_ENV = "SPA_LITE_FIGURES_ROOT"


def repo_path(path: str | Path) -> Path:
    """``path`` itself when absolute, else the same path under the repository root."""
    p = Path(path)
    return p if p.is_absolute() else REPO_ROOT / p


def figures_root() -> Path:
    """Where figures addressed to ``<repo>/figures`` go: ``$SPA_LITE_FIGURES_ROOT`` or ``<repo>/figures``."""
    env = os.environ.get(FIGURES_ROOT_ENV, "").strip()
    return repo_path(env) if env else FIGURES_DIR


def figure_path(path: str | Path) -> Path:
    """The path a figure is written to: ``path`` itself, except that with ``$SPA_LITE_FIGURES_ROOT``
    set a path under ``<repo>/figures`` moves to the same place under :func:`figures_root`. A path
    outside ``<repo>/figures`` (e.g. a study's ``<out>/figures``, a test's temporary folder) is kept."""
    p = Path(path)
    root = figures_root()
    if root == FIGURES_DIR:
        return p
    try:
        rel = Path(os.path.abspath(p)).relative_to(FIGURES_DIR)
    except ValueError:
        return p
    return root / rel


