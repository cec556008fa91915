"""Meta-World task registry: the paper's VC-1 five and any Meta-World v3 task by name.

The SPA paper (Appendix B, "VC-1") evaluates five Meta-World tasks with a 3-layer MLP
policy: button-press-topdown, drawer-open, bin-picking, hammer, assembly. Names are
accepted with or without the ``-v3`` suffix (metaworld 3.1.1 ships only v3 tasks; the
VC-1 code used v2 — see /work/shared/notes/vc1_protocol.md for what changed).
"""
from __future__ import annotations

from functools import lru_cache

# The paper's VC-1 Meta-World subset (Appendix B), in the paper's order.
VC1_METAWORLD_TASKS: tuple[str, ...] = (
    "button-press-topdown", "drawer-open", "bin-picking", "hammer", "assembly",
)
SUFFIX = "-v3"


@lru_cache(maxsize=1)
def all_tasks() -> tuple[str, ...]:
    """Every Meta-World v3 task that has a scripted expert, without the ``-v3`` suffix."""
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS
    from metaworld.policies import ENV_POLICY_MAP

    return tuple(sorted(n[: -len(SUFFIX)] for n in ALL_V3_ENVIRONMENTS if n in ENV_POLICY_MAP))


def resolve_task(name: str) -> str:
    """``"drawer-open"`` or ``"drawer-open-v3"`` → ``"drawer-open-v3"``; unknown names raise."""
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"task={name!r} must be a non-empty Meta-World task name, e.g. {VC1_METAWORLD_TASKS[0]!r}")
    short = name.strip()
    if short.endswith(SUFFIX):
        short = short[: -len(SUFFIX)]
    known = all_tasks()
    if short not in known:
        close = [t for t in known if short.split("-")[0] in t][:5]
        hint = f" (did you mean {close}?)" if close else ""
        raise ValueError(f"task={name!r} is not a Meta-World v3 task{hint}; allowed: {list(known)}")
    return short + SUFFIX


def short_name(task: str) -> str:
    """``"drawer-open-v3"`` → ``"drawer-open"`` (the name used in result tables)."""
    return resolve_task(task)[: -len(SUFFIX)]


def parse_tasks(tasks: str | list[str] | tuple[str, ...]) -> list[str]:
    """A comma-separated string or a list; ``"vc1"`` means the paper's five. Returns short names."""
    if isinstance(tasks, str):
        items = [t.strip() for t in tasks.split(",") if t.strip()]
    elif isinstance(tasks, (list, tuple)):
        items = list(tasks)
    else:
        raise ValueError(f"tasks={tasks!r} must be a comma-separated string or a list of task names")
    if not items:
        raise ValueError(f"tasks={tasks!r} is empty; give at least one task, e.g. 'vc1' or 'button-press-topdown'")
    out: list[str] = []
    for t in items:
        names = VC1_METAWORLD_TASKS if t == "vc1" else (short_name(t),)
        out += [n for n in names if n not in out]
    return out


__all__ = ["VC1_METAWORLD_TASKS", "all_tasks", "resolve_task", "short_name", "parse_tasks"]
