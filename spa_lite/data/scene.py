"""What every scene family hands to the renderer: a compiled scene plus its trajectory."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np


@dataclass
class Scene:
    """A compiled MuJoCo scene and the camera trajectory through it."""

    model: Any  # mujoco.MjModel
    data: Any  # mujoco.MjData, forward-computed
    geom_class: np.ndarray  # [ngeom] int64 class id per geom id (CLASS_NAMES)
    cam2world: np.ndarray  # [T, 4, 4] OpenCV camera-to-world of every trajectory frame
    fovy: float  # vertical field of view, degrees
    camera: str = "view"  # fixed camera of the model whose pose is overwritten per frame
    meta: dict = field(default_factory=dict)  # JSON-able description (sizes, task, counts)
    closer: Callable[[], None] | None = None  # releases simulator resources
    persistent: bool = False  # model/data outlive the scene (cached env): keep its renderer

    def close(self) -> None:
        if self.closer is not None:
            self.closer()
            self.closer = None
