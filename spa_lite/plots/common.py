"""Saving figures: PNG (and PDF for paper-style figures), written atomically."""
from __future__ import annotations

from pathlib import Path

from spa_lite.utils.io import atomic_path
from spa_lite.utils.paths import figure_path


def save_figure(fig, path: str | Path, pdf: bool = True, dpi: int = 150) -> list[Path]:
    """Save ``fig`` as ``path`` with suffix .png (and .pdf if ``pdf``); return the paths written.

    The PNG carries no timestamp metadata, so reruns write identical bytes. With
    ``$SPA_LITE_FIGURES_ROOT`` set, a path under the repository's ``figures/`` is written under that
    folder instead (:func:`spa_lite.utils.paths.figure_path`; ``make test`` uses it so that executing
    the notebooks leaves the committed figures alone); the returned paths say where.
    """
    path = figure_path(path).with_suffix("")
    out = []
    for ext in ("png", "pdf") if pdf else ("png",):
        target = path.with_suffix("." + ext)
        with atomic_path(target) as tmp:
            meta = {"Software": None} if ext == "png" else {"CreationDate": None, "Producer": None}
            fig.savefig(tmp, format=ext, dpi=dpi, bbox_inches="tight", metadata=meta)
        out.append(target)
    return out
