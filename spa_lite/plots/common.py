"""Saving figures: PNG (and PDF for paper-style figures), written atomically."""
from __future__ import annotations

from pathlib import Path

from spa_lite.utils.io import atomic_path


def save_figure(fig, path: str | Path, pdf: bool = True, dpi: int = 150) -> list[Path]:
    """Save ``fig`` as ``path`` with suffix .png (and .pdf if ``pdf``); return the paths.

    The PNG carries no timestamp metadata, so reruns write identical bytes.
    """
    path = Path(path).with_suffix("")
    out = []
    for ext in ("png", "pdf") if pdf else ("png",):
        target = path.with_suffix("." + ext)
        with atomic_path(target) as tmp:
            meta = {"Software": None} if ext == "png" else {"CreationDate": None, "Producer": None}
            fig.savefig(tmp, format=ext, dpi=dpi, bbox_inches="tight", metadata=meta)
        out.append(target)
    return out
