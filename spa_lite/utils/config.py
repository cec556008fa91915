"""Dataclass config trees: overriding leaves by dotted path (or a unique bare name), to and from dicts.

A *tree* is a dataclass whose fields may themselves be dataclasses (``SPAConfig.loss: LossConfig``).
A *leaf* is any field that is not a dataclass; its *path* is the dotted chain of field names from the
root (``"model.loss.depth_loss"``). :func:`with_overrides` replaces leaves by path — or by a leaf's
bare name where exactly one leaf of the tree has it (``"depth_loss"``), so short names keep working
where they are unambiguous — rebuilding every dataclass on the way so each ``__post_init__`` check runs.
"""
from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from typing import Any, Mapping, TypeVar, get_args, get_origin

T = TypeVar("T")


def leaf_paths(cfg: Any, prefix: str = "") -> list[str]:
    """Every leaf path of the tree instance ``cfg`` (a ``None`` sub-config has no leaves)."""
    out: list[str] = []
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v):
            out += leaf_paths(v, f"{prefix}{f.name}.")
        else:
            out.append(f"{prefix}{f.name}")
    return out


def resolve_key(cfg: Any, key: str, what: str = "config") -> str:
    """The leaf path ``key`` names in ``cfg``: itself when it is a path, else the one leaf with that bare
    name. Raises ValueError naming close matches when there is none, or the candidates when several."""
    paths = leaf_paths(cfg)
    if key in paths:
        return key
    if "." not in key:
        hits = [p for p in paths if p.rsplit(".", 1)[-1] == key]
        if len(hits) == 1:
            return hits[0]
        if len(hits) > 1:
            raise ValueError(f"{what} key {key!r} is ambiguous: it names {hits}; pass the full path")
    close = difflib.get_close_matches(key, list(dict.fromkeys(paths + [p.rsplit(".", 1)[-1] for p in paths])), n=3,
                                    cutoff=0.6)
    hint = f"; did you mean {close}?" if close else ""
    raise ValueError(f"unknown {what} key {key!r}{hint} (allowed: the dotted paths {paths}, or a path's last "
                     f"name where it is unique)")


def _set(cfg: Any, parts: list[str], value: Any) -> Any:
    head = parts[0]
    if len(parts) == 1:
        return dataclasses.replace(cfg, **{head: value})
    return dataclasses.replace(cfg, **{head: _set(getattr(cfg, head), parts[1:], value)})


def with_overrides(cfg: T, overrides: Mapping[str, Any], what: str = "config") -> T:
    """``cfg`` with the leaves named by ``overrides`` (dotted paths or unique bare names) replaced.

    All keys are resolved first (an unknown key raises before anything is built); lists given for tuple
    fields become tuples. The result is a new tree; ``cfg`` is not changed."""
    resolved = {resolve_key(cfg, k, what): v for k, v in overrides.items()}
    for path, value in resolved.items():
        if isinstance(value, list) and isinstance(get_leaf(cfg, path), tuple):
            value = tuple(value)
        cfg = _set(cfg, path.split("."), value)
    return cfg


def get_leaf(cfg: Any, path: str) -> Any:
    """The value at leaf path ``path`` of tree ``cfg``."""
    for part in path.split("."):
        cfg = getattr(cfg, part)
    return cfg


def from_preset(cls: type[T], presets: Mapping[str, Mapping[str, Any]], preset: str,
                overrides: Mapping[str, Any], what: str) -> T:
    """``cls`` built from ``presets[preset]`` with ``overrides`` on top; an unknown preset or key raises."""
    if preset not in presets:
        raise ValueError(f"preset={preset!r} does not exist; choose one of {sorted(presets)}")
    return with_overrides(cls(**presets[preset]), overrides, what)


def _dataclass_type(tp: Any) -> type | None:
    """The dataclass inside an annotation like ``LossConfig`` or ``LossConfig | None``."""
    if dataclasses.is_dataclass(tp):
        return tp
    if get_origin(tp) in (typing.Union, types.UnionType):
        hits = [a for a in get_args(tp) if dataclasses.is_dataclass(a)]
        return hits[0] if len(hits) == 1 else None
    return None


def from_dict(cls: type[T], data: Mapping[str, Any], what: str | None = None) -> T:
    """``cls`` rebuilt from its :func:`dataclasses.asdict` (e.g. a saved ``config.json`` section):
    nested dicts become their field's dataclass, lists become tuples where the default is a tuple.
    An unknown key raises, naming the allowed ones."""
    what = what or cls.__name__
    if not isinstance(data, Mapping):
        raise ValueError(f"{what}: expected a dict of fields, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(names)
    if unknown:
        raise ValueError(f"unknown {what} keys {sorted(unknown)}; allowed: {sorted(names)}")
    kw = {}
    for k, v in data.items():
        sub = _dataclass_type(hints[k])
        if sub is not None and isinstance(v, Mapping):
            v = from_dict(sub, v, f"{what}.{k}")
        elif isinstance(v, list) and get_origin(hints[k]) is tuple:
            v = tuple(v)
        kw[k] = v
    return cls(**kw)


__all__ = ["leaf_paths", "get_leaf", "resolve_key", "with_overrides", "from_preset", "from_dict"]
