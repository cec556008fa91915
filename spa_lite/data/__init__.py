"""Multi-view RGB-D datasets: generated (the kit's stand-in for ScanNet, Hypersim, NAVI, ...) or read from
real posed RGB-D folders (ScanNet's exported frames, nerfstudio's transforms.json: :mod:`spa_lite.data.folders`).

Four scene families rendered with MuJoCo's offscreen renderer (EGL): ``rooms``,
``tabletop``, ``objects`` (procedural MJCF) and ``metaworld`` (real Meta-World scenes).

World frame: MuJoCo's, metres, z up (procedural floors at z = 0; Meta-World's table top at
z = 0). Cameras: OpenCV axes (x right, y down, z forward), ``cam2world`` [4, 4];
``K`` with pixel centres at integer + 0.5 (:mod:`spa_lite.data.cameras`). Depth is
z-depth in metres, 0 where nothing was hit; ``semantic`` indexes :data:`CLASS_NAMES`.

>>> path = build_dataset(family="objects", scenes=4, views=4, size=64, seed=0)
>>> ds = load_dataset(path, split="train"); ds[0]["rgb"].shape   # [V, 3, H, W]
"""
from spa_lite.data.build import build_dataset, check_family, data_root, load_dataset, resolve_params
from spa_lite.data.classes import CLASS_NAMES, NUM_CLASSES
from spa_lite.data.families import FAMILIES
from spa_lite.data.mix import allocate, parse_mix
from spa_lite.data.store import CorruptSampleError, verify

__all__ = ["build_dataset", "check_family", "load_dataset", "resolve_params", "data_root", "CLASS_NAMES",
           "NUM_CLASSES", "FAMILIES", "parse_mix", "allocate", "verify", "CorruptSampleError"]
