"""Atomic writes: a file is either absent or complete, never half-written.

Each writer writes to a temporary file in the target's folder, flushes and fsyncs it,
then ``os.replace``-s it over the target (atomic on POSIX).
"""
from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator


STALE_TMP_SECONDS = 24 * 3600  # a temporary file older than this was left by a killed writer


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_CLEANED: set[str] = set()  # folders already swept by this process (a sweep lists the whole folder)


def _clean_stale(path: Path) -> None:
    """Remove temporary files left in ``path``'s folder by a writer killed more than a day ago (once per
    folder and process)."""
    import time

    key = str(path.parent.resolve())
    if key in _CLEANED:
        return
    _CLEANED.add(key)
    now = time.time()
    for old in path.parent.glob(".*.tmp"):
        try:
            if now - old.stat().st_mtime > STALE_TMP_SECONDS:
                old.unlink()
        except OSError:
            pass


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` atomically. The file
    gets the permissions a plain ``open`` would give (0666 minus the umask), not mkstemp's 0600."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _clean_stale(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def _json_default(o: Any) -> Any:
    try:
        import numpy as np

        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:  # pragma: no cover
        pass
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def atomic_write_json(path: str | os.PathLike, obj: Any, indent: int = 2) -> None:
    atomic_write_text(path, json.dumps(obj, indent=indent, sort_keys=False, default=_json_default) + "\n")


def read_json(path: str | os.PathLike) -> Any:
    """The parsed file; a broken file raises ``ValueError`` naming it (``json.JSONDecodeError`` alone
    names only the line and column)."""
    with open(path, "r", encoding="utf-8") as f:
        try:
            return json.load(f)
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise ValueError(f"{str(path)!r} is not valid JSON: {e}") from e


def _numpy_array_globals() -> list:
    """What rebuilding a plain numeric numpy array needs (checkpoints written before the RNG state was
    stored as tensors hold numpy's state array). None of these runs code: the array's contents are read by
    the same restricted unpickler."""
    import numpy as np

    core = getattr(np, "_core", None) or np.core
    dtypes = [type(np.dtype(t)) for t in ("uint8", "int32", "int64", "uint32", "float32", "float64", "bool")]
    return [core.multiarray._reconstruct, core.multiarray.scalar, np.ndarray, np.dtype, *dtypes]


def load_error_reason(e: BaseException) -> str:
    """One short line for a failed ``torch.load``: the global a refused pickle names, else the first line."""
    import re

    found = re.search(r"Unsupported global: GLOBAL (\S+)", str(e))
    if found is not None:
        return f"it names {found.group(1)}"
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def safe_torch_load(path: str | os.PathLike, what: str = "file", map_location: Any = "cpu") -> Any:
    """``torch.load(path, weights_only=True)``: tensors, numpy arrays and plain containers only.

    A pickle that names any other Python object (one whose ``__reduce__`` would run code) is refused
    before anything in it runs, with a ``ValueError`` naming ``what`` and the file. Every file a user can
    name, and every cache the kit writes, is read through this.
    """
    import pickle

    import torch

    try:
        with torch.serialization.safe_globals(_numpy_array_globals()):
            return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as e:
        if "Unsupported global" not in str(e):  # not a pickle at all (a text file, a truncated download)
            raise ValueError(f"{what}={str(path)!r} cannot be read as a torch file (not a torch.save "
                             f"archive or pickle)") from e
        reason = load_error_reason(e)
        raise ValueError(f"{what}={str(path)!r} is refused: it holds pickled Python objects beyond tensors and "
                         f"plain containers, and spa-lite never runs code from a file ({reason}); allowed: a "
                         f"file written by spa-lite or torch.save of tensors, dicts, lists and numbers") from e
    except Exception as e:  # not a torch file: the restricted unpickler fails in many ways (KeyError, EOFError, ...)
        reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ValueError(f"{what}={str(path)!r} cannot be read as a torch file: {reason}") from e


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> None:
    """``torch.save`` atomically, byte-reproducibly: saved through a file object, the zip archive's inner folder
    is torch's fixed ``archive/`` rather than the temporary file's random name (which made two saves of the
    same tensors differ, and a re-released encoder change its sha256)."""
    import torch

    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        torch.save(obj, f)


def atomic_write_csv(path: str | os.PathLike, df) -> None:
    """Write a pandas DataFrame as CSV atomically (no index)."""
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False)
