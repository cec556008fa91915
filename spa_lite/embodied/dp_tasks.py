"""The diffusion-policy Meta-World benchmark's tasks: the paper's 48, their difficulty groups, the default subset,
the task aliases, and the paper's own per-task numbers for a subset (:mod:`spa_lite.embodied.diffusion`)."""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from spa_lite.embodied.tasks import parse_tasks

# The paper's 48 Meta-World tasks (Appendix, "Meta-World"), in the paper's order.
DP_METAWORLD_TASKS: tuple[str, ...] = (
    "button-press-wall", "door-close", "door-unlock", "drawer-close", "drawer-open", "faucet-close", "plate-slide",
    "plate-slide-back", "plate-slide-side", "window-close", "basketball", "bin-picking", "box-close", "coffee-push",
    "assembly", "disassemble", "push-wall", "shelf-place", "door-open", "button-press", "sweep-into", "door-lock",
    "reach-wall", "hammer", "stick-push", "button-press-topdown", "handle-press-side", "plate-slide-back-side",
    "sweep", "button-press-topdown-wall", "handle-press", "push", "coffee-pull", "dial-turn", "reach",
    "coffee-button", "pick-place-wall", "stick-pull", "hand-insert", "peg-insert-side", "pick-place",
    "faucet-open", "push-back", "lever-pull", "handle-pull", "soccer", "window-open", "pick-out-of-hole",
)

# Difficulty groups of Seo et al. 2022 (Masked World Models), as DP3 reports Meta-World (easy 28, medium 11,
# hard 6, very hard 5 of the 50 tasks); the paper's 48 leave out handle-pull-side and peg-unplug-side (easy).
_GROUPS = {
    "easy": ("button-press", "button-press-topdown", "button-press-topdown-wall", "button-press-wall",
             "coffee-button", "dial-turn", "door-close", "door-lock", "door-open", "door-unlock", "drawer-close",
             "drawer-open", "faucet-close", "faucet-open", "handle-press", "handle-press-side", "handle-pull",
             "handle-pull-side", "lever-pull", "plate-slide", "plate-slide-back", "plate-slide-back-side",
             "plate-slide-side", "reach", "reach-wall", "window-close", "window-open", "peg-unplug-side"),
    "medium": ("basketball", "bin-picking", "box-close", "coffee-pull", "coffee-push", "hammer", "peg-insert-side",
               "push-wall", "soccer", "sweep", "sweep-into"),
    "hard": ("assembly", "hand-insert", "pick-out-of-hole", "pick-place", "push", "push-back"),
    "very-hard": ("shelf-place", "disassemble", "stick-pull", "stick-push", "pick-place-wall"),
}
DIFFICULTY: dict[str, str] = {t: g for g, ts in _GROUPS.items() for t in ts}
DIFFICULTY_GROUPS: tuple[str, ...] = tuple(_GROUPS)  # easy, medium, hard, very-hard

# The default budget's subset: the paper's VC-1 five (button-press-topdown, drawer-open, bin-picking, hammer,
# assembly) plus reach, push and stick-push, so that every difficulty group has at least one task.
DP_DEFAULT_TASKS: tuple[str, ...] = ("button-press-topdown", "drawer-open", "reach", "bin-picking", "hammer",
                                     "assembly", "push", "stick-push")
TASK_ALIASES = {"dp48": DP_METAWORLD_TASKS, "dp-default": DP_DEFAULT_TASKS}

SUITE = "metaworld-dp"  # the results' suite column (the VC-1 MLP evaluation is "metaworld-lite")
STATE = "state"  # the encoder spec of the privileged-state ceiling (39-D Meta-World state, no image)
DP_CEILING = "dp-state-oracle"
DP_HORIZON = 200  # DP3's MetaWorldEnv episode_length


def parse_dp_tasks(tasks) -> list[str]:
    """:func:`spa_lite.embodied.tasks.parse_tasks` plus the aliases ``"dp48"`` (the paper's 48) and
    ``"dp-default"`` (the default budget's 8); unknown names fail at once, listing the valid ones."""
    items = [t.strip() for t in tasks.split(",") if t.strip()] if isinstance(tasks, str) else tasks
    if isinstance(items, (list, tuple)):
        expanded: list = []
        for t in items:
            expanded += list(TASK_ALIASES[t]) if isinstance(t, str) and t in TASK_ALIASES else [t]
        items = expanded
    return parse_tasks(items)



def paper_task_name(task: str) -> str:
    """Our Meta-World name → the paper's table name (``"button-press-topdown"`` → ``"ButtonPressTopdown"``)."""
    return "".join(p.capitalize() for p in str(task).split("-"))


def paper_dp_means(tasks=None, paper_dir: str | Path | None = None) -> pd.DataFrame:
    """The paper's Diffusion-Policy Meta-World mean ± std (over its 3 seeds) per method, over ``tasks`` (ours, by
    name; default all 48) from its per-task table ``data/paper/appx_mw.csv`` by
    :func:`spa_lite.paper.metrics.benchmark_means` — so a subset of ours reads beside the paper's same subset."""
    from spa_lite.paper.metrics import benchmark_means
    from spa_lite.utils.paths import repo_path

    df = pd.read_csv((Path(paper_dir) if paper_dir is not None else repo_path("data/paper")) / "appx_mw.csv")
    if tasks is not None:
        names = {paper_task_name(t) for t in parse_dp_tasks(tasks)}
        missing = sorted(names - set(df["task"]))
        if missing:
            raise ValueError(f"tasks={tasks!r}: {missing} are not in the paper's Meta-World table")
        df = df[df["task"].isin(names)]
    return benchmark_means(df)[["method", "n_tasks", "n_seeds", "mean", "std"]]


__all__ = ["DP_METAWORLD_TASKS", "DIFFICULTY", "DIFFICULTY_GROUPS", "DP_DEFAULT_TASKS", "TASK_ALIASES", "SUITE", "STATE", "DP_CEILING",
           "DP_HORIZON", "parse_dp_tasks", "paper_task_name", "paper_dp_means"]
