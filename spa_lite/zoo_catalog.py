"""The shipped encoders' catalogue: where releases live, their cards, and the package's manifest of
their hashes. Loading a release by name (``zoo:<name>``) needs only this; training and releasing recipes
is :mod:`spa_lite.zoo`, which re-exports everything here."""
from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

from spa_lite.utils.paths import REPO_ROOT

FORMAT = "spa-lite-zoo/1"
ENCODER_FILE, CARD_FILE, CURVE_FILE, REFERENCE_FILE = "encoder.pt", "card.json", "curve.csv", "reference.npz"


def zoo_dir() -> Path:
    """Where releases live: ``$SPA_LITE_ZOO`` or ``<repo>/data/encoders``."""
    return Path(os.environ.get("SPA_LITE_ZOO") or default_zoo_dir())


def list_releases(root: str | Path | None = None) -> list[str]:
    root = Path(root) if root is not None else zoo_dir()
    return sorted(p.parent.name for p in root.glob(f"*/{CARD_FILE}")) if root.is_dir() else []


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# The hashes of the shipped releases live in the package, not beside the weights: a card can be
# rewritten together with its weights, the package's manifest only with the code (see zoo_path).
MANIFEST = Path(__file__).with_name("zoo_manifest.json")
MANIFEST_FORMAT = "spa-lite-zoo-manifest/1"
CARD_KEYS = ("name", "method", "step", "sha256", "size_bytes", "cpu_hours")  # what the tools read from a card


def default_zoo_dir() -> Path:
    return REPO_ROOT / "data" / "encoders"


def read_manifest(path: str | Path = MANIFEST) -> dict[str, dict[str, Any]]:
    """release name -> {"sha256", "size_bytes"} of the package's manifest."""
    from spa_lite.utils.io import read_json

    path = Path(path)
    if not path.is_file():
        return {}
    man = read_json(path)
    if not isinstance(man, dict) or man.get("format") != MANIFEST_FORMAT or not isinstance(man.get("releases"), dict):
        raise ValueError(f"{str(path)!r} is not a zoo manifest (format {MANIFEST_FORMAT!r} with 'releases')")
    return man["releases"]


def record_in_manifest(name: str, sha256: str, size_bytes: int, path: str | Path = MANIFEST) -> None:
    from spa_lite.utils.io import atomic_write_json

    releases = dict(read_manifest(path))
    releases[name] = {"sha256": sha256, "size_bytes": int(size_bytes)}
    atomic_write_json(path, {"format": MANIFEST_FORMAT, "releases": dict(sorted(releases.items()))})


def _check_name(name: str, root: Path) -> None:
    """A release name is one folder name of the zoo (``zoo:../x`` would leave it, and every ``zoo:../X``
    would share the results folder ``zoo-..``)."""
    if not name or name in (".", "..") or "/" in name or "\\" in name or name != name.strip():
        raise ValueError(f"encoder='zoo:{name}' is not a release name; allowed: {list_releases(root)} (in {root})")


def read_card(name: str, root: str | Path | None = None) -> dict:
    """The card of release ``name``: a broken or incomplete card is named with what is wrong."""
    from spa_lite.utils.io import read_json

    root = Path(root) if root is not None else zoo_dir()
    _check_name(name, root)
    card = root / name / CARD_FILE
    if not card.is_file():
        raise ValueError(f"encoder='zoo:{name}' is not a release; allowed: {list_releases(root)} (in {root})")
    data = read_json(card)
    if not isinstance(data, dict):
        raise ValueError(f"card {str(card)!r} holds a {type(data).__name__}, not a release card")
    missing = [k for k in CARD_KEYS if k not in data]
    if missing:
        raise ValueError(f"card {str(card)!r} lacks {missing}; a release card has {list(CARD_KEYS)} "
                         f"(rebuild it: python -m spa_lite.zoo regenerate {name})")
    return data


def zoo_path(name: str, root: str | Path | None = None, verify: bool = True,
             manifest: str | Path | None = "auto") -> Path:
    """The weights file of release ``name`` after checking its sha256.

    The hash is checked against the card and, for the shipped zoo (``data/encoders``; ``manifest="auto"``)
    or any ``manifest`` named, against the package's manifest :data:`MANIFEST` as well: a release missing
    from it, or whose weights and card were replaced together, is refused. A zoo of the user's own
    (``$SPA_LITE_ZOO``) is checked against its cards only. Either way the weights are read with
    ``weights_only=True``, so no file runs code.
    """
    root = Path(root) if root is not None else zoo_dir()
    card = read_card(name, root)
    path = root / name / ENCODER_FILE
    if not path.is_file():
        raise ValueError(f"encoder='zoo:{name}': {path} is missing (a Git LFS pointer or a partial checkout?)")
    if manifest == "auto":
        manifest = MANIFEST if root.resolve() == default_zoo_dir().resolve() else None
    trusted = None
    if manifest is not None:
        entry = read_manifest(manifest).get(name)
        if entry is None:
            raise ValueError(f"encoder='zoo:{name}' is not in the package's manifest {str(manifest)!r}; allowed: "
                             f"{sorted(read_manifest(manifest))} (`python -m spa_lite.zoo release` records a new "
                             f"release there)")
        trusted = entry["sha256"]
        if card["sha256"] != trusted:
            raise ValueError(f"encoder='zoo:{name}': its card's sha256 ({card['sha256'][:12]}…) differs from the "
                             f"package's manifest ({trusted[:12]}…); the release was replaced")
    if verify:
        got = sha256_file(path)
        if got != card["sha256"] or (trusted is not None and got != trusted):
            raise ValueError(f"encoder='zoo:{name}': {path} does not match the sha256 in its card "
                             f"({card['sha256'][:12]}…); the file is corrupt or was replaced")
    return path


__all__ = ["FORMAT", "ENCODER_FILE", "CARD_FILE", "CURVE_FILE", "REFERENCE_FILE", "zoo_dir", "default_zoo_dir",
           "list_releases", "sha256_file", "MANIFEST", "MANIFEST_FORMAT", "CARD_KEYS", "read_manifest",
           "record_in_manifest", "read_card", "zoo_path"]
