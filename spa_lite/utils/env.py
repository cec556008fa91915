"""The environment a result was produced in, saved beside every result."""
from __future__ import annotations

import os
import platform
import subprocess
import sys
from datetime import datetime, timezone
from importlib import metadata

PACKAGES = ("torch", "numpy", "scipy", "pandas", "matplotlib", "mujoco", "metaworld",
            "gymnasium", "papermill", "nbval", "spa-lite")


def _git_commit() -> str | None:
    try:
        here = os.path.dirname(os.path.abspath(__file__))
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                             text=True, timeout=5)
        return out.stdout.strip() or None
    except Exception:
        return None


def package_versions(packages) -> dict:
    """``{package: installed version or None}`` for each distribution name in ``packages``."""
    versions = {}
    for p in packages:
        try:
            versions[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            versions[p] = None
    return versions


def environment_info() -> dict:
    """Python, platform, CPU count, torch threads, package versions, git commit, UTC time."""
    versions = package_versions(PACKAGES)
    info = {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "packages": versions,
        "git_commit": _git_commit(),
        "time_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "env": {k: os.environ.get(k) for k in ("MUJOCO_GL", "OMP_NUM_THREADS", "CUDA_VISIBLE_DEVICES")},
    }
    try:
        import torch

        info["torch_threads"] = torch.get_num_threads()
        info["cuda"] = torch.cuda.is_available()
        if info["cuda"]:
            info["cuda_device"] = torch.cuda.get_device_name(0)
    except ImportError:  # pragma: no cover
        pass
    return info
