"""The global semantic vocabulary shared by every scene family.

``semantic`` maps hold indices into :data:`CLASS_NAMES`; 0 is void (background, sky,
anything no geometry covers — those pixels also have depth 0). The ids are fixed: a
dataset built today and one built later agree on them, and a mix of families shares one
vocabulary, so a semantic head sees the same class for "table" in ``rooms`` and
``tabletop``.
"""
from __future__ import annotations

CLASS_NAMES: tuple[str, ...] = (
    "void",        # 0: background / nothing rendered
    "floor",       # 1
    "wall",        # 2
    "ceiling",     # 3
    "table",       # 4: dining/desk tables in rooms, the work table in tabletop/metaworld
    "chair",       # 5
    "shelf",       # 6
    "cabinet",     # 7
    "bed",         # 8
    "sofa",        # 9
    "lamp",        # 10
    "block",       # 11: box-shaped small object
    "ball",        # 12
    "can",         # 13: cylinder-shaped small object
    "bottle",      # 14
    "mug",         # 15
    "bowl",        # 16
    "object",      # 17: compound object on the turntable (objects family)
    "turntable",   # 18
    "robot",       # 19: the Sawyer arm, pedestal and gripper (metaworld)
    "task_object", # 20: Meta-World task objects (drawer, button box, bins, hammer, ...)
)
CLASS_IDS: dict[str, int] = {name: i for i, name in enumerate(CLASS_NAMES)}
NUM_CLASSES = len(CLASS_NAMES)
