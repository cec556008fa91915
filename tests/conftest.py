"""Shared test settings: 1 torch thread (CI has 2 cores), headless MuJoCo, no GUI backend."""
import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("MPLBACKEND", "Agg")

import torch  # noqa: E402

torch.set_num_threads(1)
