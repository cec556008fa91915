"""The registry of scene families: their option dataclasses, builders and defaults."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable

from spa_lite.data import metaworld_scenes, objects, rooms, tabletop


@dataclass(frozen=True)
class Family:
    name: str
    options: type  # dataclass of family options, validated in __post_init__
    make_scene: Callable  # (rng, frames, options) -> Scene
    interval: int  # default frame interval between a sample's views (App. E.1)
    key: int  # stable id in the seed tree, so adding a family never reseeds another
    release: Callable[[], None] | None = None  # frees cached simulator resources after a build


FAMILIES: dict[str, Family] = {
    "rooms": Family("rooms", rooms.RoomsOptions, rooms.make_scene, interval=3, key=1),
    "tabletop": Family("tabletop", tabletop.TabletopOptions, tabletop.make_scene, interval=2, key=2),
    "objects": Family("objects", objects.ObjectsOptions, objects.make_scene, interval=4, key=3),
    "metaworld": Family("metaworld", metaworld_scenes.MetaworldOptions, metaworld_scenes.make_scene,
                        interval=2, key=4, release=metaworld_scenes.release),
}


def option_names(family: str) -> list[str]:
    return [f.name for f in dataclasses.fields(FAMILIES[family].options)]


def split_options(families: list[str], options: dict[str, Any]) -> dict[str, Any]:
    """Family name → its validated options object; an option no family accepts is an error."""
    accepted = sorted({n for f in families for n in option_names(f)})
    unknown = [k for k in options if k not in accepted]
    if unknown:
        raise ValueError(f"family option(s) {unknown} not accepted by {families}; allowed: {accepted}")
    return {f: FAMILIES[f].options(**{k: v for k, v in options.items() if k in option_names(f)})
            for f in families}
