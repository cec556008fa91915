"""Fused CPU kernels for the two gathers that dominate a CPU training step, with the pure-PyTorch
paths kept as the fallback (and the CUDA path).

- ``trilinear``: sampling a channels-last volume at the render's sample points, all channels from
  one set of 8 corners, plus the SDF's analytic spatial gradient (render/grid.py defines it);
- ``deform_attn``: multi-view deformable attention over the (voxel, view) pairs that see each
  other, bilinear sampling, masked softmax and weighted sum in one pass (model/deform_attn.py).

Both have forward and backward in C++ (``csrc/``), compiled with ``torch.utils.cpp_extension``
by ``make setup`` (``python -m spa_lite.kernels build``) into ``<venv>/spa_lite_kernels/`` (or
``$SPA_LITE_KERNELS_DIR``). The library's name hashes the sources, torch's version, the flags and
the CPU, so a changed source or another machine simply finds no library until rebuilt. Nothing is
compiled at import or at run time: without a built library every caller takes the PyTorch path.

Which path runs: :func:`use_kernels` says yes only for CPU tensors of float32 / float64, when the
library is loaded and the mode allows it. The mode comes from ``$SPA_LITE_KERNELS``:
``auto`` (default: the kernels when built), ``off`` (always the PyTorch path) or ``on`` (the
kernels, and an error if they are not built); :func:`set_mode` and :func:`forced_mode` change it
in-process (tests use them).
"""
from __future__ import annotations

import contextlib
import hashlib
import os
import platform
import sys
import warnings
from pathlib import Path
from typing import Iterator

import torch

MODES = ("auto", "off", "on")
ENV_MODE = "SPA_LITE_KERNELS"
ENV_DIR = "SPA_LITE_KERNELS_DIR"
SOURCES = ("trilinear.cpp", "deform_attn.cpp")
CSRC = Path(__file__).resolve().parent / "csrc"
# -ffp-contract=off: no fused multiply-adds, so the arithmetic rounds like ATen's separate ops
CFLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-fopenmp")
LDFLAGS = ("-fopenmp",)

_state: dict = {"mode": None, "loaded": None, "error": None}


def _check_mode(mode: str, name: str) -> str:
    if mode not in MODES:
        raise ValueError(f"{name}={mode!r} is not allowed; choose one of {list(MODES)}")
    return mode


def mode() -> str:
    """The current mode: :func:`set_mode`'s, else ``$SPA_LITE_KERNELS``, else ``auto``."""
    if _state["mode"] is not None:
        return _state["mode"]
    return _check_mode(os.environ.get(ENV_MODE, "auto").strip().lower() or "auto", ENV_MODE)


def set_mode(new: str | None) -> None:
    """Set the mode in this process (``None``: back to ``$SPA_LITE_KERNELS``)."""
    _state["mode"] = None if new is None else _check_mode(new, "mode")


@contextlib.contextmanager
def forced_mode(new: str) -> Iterator[None]:
    """``with forced_mode("off"): ...`` runs the block on the PyTorch paths (or ``"on"``: kernels)."""
    old = _state["mode"]
    set_mode(new)
    try:
        yield
    finally:
        _state["mode"] = old


def _cpu_id() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            lines = [ln for ln in f if ln.startswith(("model name", "flags"))]
        return "".join(sorted(set(lines)))
    except OSError:
        return platform.processor() or platform.machine()


def library_name() -> str:
    """``spa_lite_kernels_<hash>``: of the sources, torch's version, the flags and the CPU."""
    h = hashlib.sha256()
    for src in SOURCES:
        h.update((CSRC / src).read_bytes())
    h.update(" ".join((torch.__version__, sys.version, *CFLAGS, *LDFLAGS, _cpu_id())).encode())
    return f"spa_lite_kernels_{h.hexdigest()[:16]}"


def build_dir() -> Path:
    return Path(os.environ.get(ENV_DIR) or Path(sys.prefix) / "spa_lite_kernels")


def library_path() -> Path:
    return build_dir() / library_name() / f"{library_name()}.so"


def build(verbose: bool = False) -> Path:
    """Compile the library (a no-op when it exists) and return its path. Needs g++, the Python
    headers and ninja (``environment.txt``)."""
    path = library_path()
    if path.is_file():
        return path
    from torch.utils.cpp_extension import load

    # ninja lives beside the venv's python, which need not be on PATH
    os.environ["PATH"] = str(Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", "")
    path.parent.mkdir(parents=True, exist_ok=True)
    load(name=library_name(), sources=[str(CSRC / s) for s in SOURCES], build_directory=str(path.parent),
         extra_cflags=list(CFLAGS), extra_ldflags=list(LDFLAGS), is_python_module=False, verbose=verbose)
    if not path.is_file():
        raise RuntimeError(f"the kernel build finished but {path} is missing")
    _state["loaded"] = True
    import shutil

    for old in build_dir().glob("spa_lite_kernels_*"):  # builds of older sources or other machines
        if old.is_dir() and old != path.parent:
            shutil.rmtree(old, ignore_errors=True)
    return path


def available() -> bool:
    """Whether the built library is loaded (loading it on first call; never compiling)."""
    if _state["loaded"] is None:
        path = library_path()
        if not path.is_file():
            _state["loaded"], _state["error"] = False, f"no built library at {path} (run `make setup`)"
        else:
            try:
                torch.ops.load_library(str(path))
                _state["loaded"] = True
            except (OSError, RuntimeError) as e:  # e.g. built for another torch
                _state["loaded"], _state["error"] = False, f"{path} did not load: {e}"
                warnings.warn(f"spa_lite.kernels: {_state['error']}; using the PyTorch paths", stacklevel=2)
    return bool(_state["loaded"])


def unavailable_reason() -> str | None:
    return None if available() else _state["error"]


def use_kernels(*tensors: torch.Tensor | None) -> bool:
    """True when the fused kernels should run on ``tensors`` (CPU, one float32/float64 dtype)."""
    m = mode()
    if m == "off":
        return False
    if not available():
        if m == "on":
            raise RuntimeError(f"{ENV_MODE}=on but the fused kernels are unavailable: {_state['error']}")
        return False
    ts = [t for t in tensors if t is not None]
    dtypes = {t.dtype for t in ts}
    return all(t.device.type == "cpu" for t in ts) and len(dtypes) == 1 and dtypes <= {torch.float32, torch.float64}


__all__ = ["MODES", "mode", "set_mode", "forced_mode", "build", "available", "unavailable_reason", "use_kernels",
           "library_path"]
