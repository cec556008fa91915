"""Config presets: a preset's fields merged with the caller's overrides (the caller wins)."""
from __future__ import annotations

import dataclasses
from typing import Any, Mapping, TypeVar

T = TypeVar("T")


def from_preset(cls: type[T], presets: Mapping[str, Mapping[str, Any]], preset: str,
                overrides: Mapping[str, Any], what: str) -> T:
    """``cls(**{**presets[preset], **overrides})``; an unknown preset or key raises ValueError.

    ``what`` names the config in messages (e.g. "encoder" → "unknown encoder config keys").
    """
    if preset not in presets:
        raise ValueError(f"preset={preset!r} does not exist; choose one of {sorted(presets)}")
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = set(overrides) - fields
    if unknown:
        raise ValueError(f"unknown {what} config keys {sorted(unknown)}; allowed: {sorted(fields)}")
    return cls(**{**presets[preset], **overrides})
