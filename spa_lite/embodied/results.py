"""Long-format embodied results (the same columns as ``data/paper/`` per-task tables).

Columns: ``benchmark`` ("metaworld"), ``suite`` ("metaworld-lite": our VC-1-style
Meta-World evaluation at lite scale), ``task`` (short name, e.g. "drawer-open"),
``method`` (encoder name), ``seed`` (training seed), ``value`` (success rate in percent,
0–100), plus ``value_raw`` (successes / episodes), ``scale`` ("percent") and ``note``
(the scoring rule, e.g. "success at final step; last epoch; 10 episodes").

Per-episode results (:func:`episode_frame`, ``episodes.csv``): ``task``, ``method``, ``seed``,
``episode`` (0-based index within the seed), ``episode_seed`` (``seed + episode``),
``success`` (at the final step — or at any step when the evaluation scores ``success="any"``:
the outcome the ``value`` column counts), ``success_any``, ``first_success_step`` (−1: never).
"""
from __future__ import annotations

import re
from pathlib import Path

import pandas as pd

from spa_lite.embodied.budgets import score_rule_text
from spa_lite.utils.io import read_json

BENCHMARK = "metaworld"
SUITE = "metaworld-lite"
_RULE = re.compile(r"last (?:epoch|step)[^;,]*|max over evals[^;]*")  # a note's scoring rule
RANDOM = ("random-tiny", "random:tiny")  # random init's names in the two comparison schemas
CEILINGS = ("state-oracle",)
COLUMNS = ["benchmark", "suite", "task", "method", "seed", "value", "value_raw", "scale", "note"]


def result_row(task: str, method: str, seed: int, successes: int, episodes: int, note: str = "") -> dict:
    """One (task, method, seed) row; value = 100 · successes / episodes."""
    if episodes <= 0:
        raise ValueError(f"episodes={episodes} must be positive")
    return {"benchmark": BENCHMARK, "suite": SUITE, "task": task, "method": method, "seed": int(seed),
            "value": 100.0 * successes / episodes, "value_raw": f"{successes}/{episodes}", "scale": "percent",
            "note": note}


def episode_frame(method: str, episodes: dict[tuple[str, int], list[dict]], success_key: str | None = None
                  ) -> pd.DataFrame:
    """Per-episode rows from ``{(task, seed): [rollout result, ...]}`` (rollout results as
    :func:`spa_lite.embodied.rollout.rollout_episode` returns them)."""
    from spa_lite.embodied.stats import EPISODE_COLUMNS

    rows = []
    for (task, seed), eps in episodes.items():
        for r in eps:
            key = success_key or "success_final"
            rows.append({"task": task, "method": method, "seed": int(seed),
                         "episode": int(r["episode_seed"]) - int(seed), "episode_seed": int(r["episode_seed"]),
                         "success": bool(r[key]), "success_any": bool(r["success_any"]),
                         "first_success_step": int(r["first_success_step"])})
    return pd.DataFrame(rows, columns=EPISODE_COLUMNS)


def score_rule(df: pd.DataFrame) -> str:
    """The scoring rule(s) of a results frame, from its ``note`` column ("last epoch" or
    "max over evals every N epochs (VC-1)")."""
    rules = []
    for note in df["note"].dropna().unique():
        parts = [p.strip() for p in str(note).split(";")]
        rules += [m.group(0) for p in parts if (m := _RULE.search(p))]
    return " / ".join(dict.fromkeys(rules)) or "unknown"


def to_frame(rows: list[dict]) -> pd.DataFrame:
    df = pd.DataFrame(rows, columns=COLUMNS)
    return df.sort_values(["method", "task", "seed"], kind="stable").reset_index(drop=True)


def task_means(df: pd.DataFrame) -> pd.DataFrame:
    """Mean ± std over seeds per (method, task), plus each method's mean success rate ("mean")."""
    g = df.groupby(["method", "task"], sort=True)["value"]
    out = pd.DataFrame({"mean": g.mean(), "std": g.std(ddof=0), "seeds": g.count()}).reset_index()
    overall = df.groupby(["method", "seed"])["value"].mean().groupby("method")
    tot = pd.DataFrame({"task": "mean", "mean": overall.mean(), "std": overall.std(ddof=0),
                        "seeds": overall.count()}).reset_index()
    return pd.concat([out, tot], ignore_index=True)


def success_table(df: pd.DataFrame, decimals: int = 1) -> pd.DataFrame:
    """Methods × tasks table of "mean±std" strings over seeds (the paper's table layout), with a
    ``score`` column saying which evaluation the numbers are (last epoch or VC-1's running max)."""
    m = task_means(df)
    m["cell"] = [f"{a:.{decimals}f}±{b:.{decimals}f}" for a, b in zip(m["mean"], m["std"])]
    tab = m.pivot(index="method", columns="task", values="cell")
    cols = [c for c in tab.columns if c != "mean"] + ["mean"]
    tab = tab[cols].copy()
    tab["score"] = [score_rule(df[df["method"] == meth]) for meth in tab.index]
    return tab


__all__ = ["BENCHMARK", "SUITE", "COLUMNS", "result_row", "episode_frame", "score_rule", "to_frame", "task_means",
           "success_table", "RANDOM", "CEILINGS", "read_comparison", "random_of", "paired_of", "comparison_file", "result_schema"]


# ----------------------------------------------------------------------------- one shape for a comparison
def comparison_file(folder: Path) -> Path:
    p = folder / "result.json"
    return p if p.is_file() else folder / "comparison.json"


def result_schema(r: dict) -> str | None:
    """``"comparison"`` (Meta-World / kitchen / diffusion), ``"cortexbench"`` or None (another kind of result)."""
    if "methods" in r and "pixel_methods" in r:
        return "comparison"
    if "per_task" in r and "intervals" in r:
        return "cortexbench"
    return None


def read_comparison(folder: str | Path, r: dict | None = None) -> dict:
    """One comparison folder's ``result.json`` in one shape, whichever engine wrote it:
    ``{"methods": {m: {"mean": iv, "tasks": {task: estimate}}}, "ceiling": m | None, "differences":
    [{"a", "b", "difference": iv, "verdict", "p_holm"}], "score": str, "budget": str}``, and for the comparison
    schema ``"ceiling_gaps": {m: iv}`` (the paired ceiling − m difference of each pixel method).

    Two schemas exist, read into this one shape: the Meta-World / kitchen / diffusion comparison
    (``methods`` with per-task intervals) and the CortexBench suites' (``per_task`` means, ``intervals``).
    ``r``: the file's contents when the caller has read it already."""
    folder = Path(folder)
    p = comparison_file(folder)
    r = read_json(p) if r is None else r
    budget = r.get("budget", "-")
    if isinstance(budget, dict):
        budget = budget.get("name") or budget.get("label") or "-"
    out: dict = {"source": p, "budget": budget, "differences": []}
    kind = result_schema(r)
    if kind == "comparison":
        order = list(r["pixel_methods"]) + ([r["ceiling"]] if r.get("ceiling") else [])
        out["methods"] = {m: {"mean": r["methods"][m]["mean"],
                              "tasks": {t: v["estimate"] for t, v in r["methods"][m]["tasks"].items()}} for m in order}
        out["ceiling"] = r.get("ceiling")
        out["score"] = r.get("score_rule", "success rate (%)")
        out["differences"] = r.get("differences", [])
        # the paired ceiling − method differences (the comparison keeps them apart from the pixel methods' pairs)
        out["ceiling_gaps"] = {m: g["difference"] for m, g in (r.get("gap_to_ceiling") or {}).items()
                               if isinstance(g, dict) and "difference" in g}
    elif kind == "cortexbench":
        means = r["intervals"]["methods"]
        out["methods"] = {m: {"mean": means[m], "tasks": {t: v["mean"] for t, v in r["per_task"][m].items()}}
                          for m in r["per_task"]}
        out["ceiling"] = next((m for m in out["methods"] if m in CEILINGS), None)
        out["score"] = r.get("score", "-")
        rules = {score_rule_text(q.get("score", "last"), q.get("eval_every", 0)) for q in r.get("params", {}).values()
                 if isinstance(q, dict)}
        if len(rules) == 1:  # which evaluation the numbers are: the last epoch, or the running max (issue 30)
            out["score"] += f"; {rules.pop()}"
        out["differences"] = r["intervals"].get("differences", [])
    else:
        raise ValueError(f"folder={str(folder)!r}: {p.name} is neither a comparison nor a CortexBench result")
    return out


def random_of(methods) -> str | None:
    return next((m for m in RANDOM if m in methods), None)


def paired_of(cmp: dict, a: str, b: str) -> dict | None:
    """The paired difference a − b from the recorded differences (either orientation), or from the ceiling gaps
    when one of them is the ceiling; what does not depend on the orientation (``p_value``, ``n_units``,
    ``level``, ...) is kept."""
    gaps = cmp.get("ceiling_gaps") or {}
    if a == cmp.get("ceiling") and b in gaps:
        return gaps[b]
    if b == cmp.get("ceiling") and a in gaps:
        iv = gaps[a]
        return {**iv, "estimate": -iv["estimate"], "lo": -iv["hi"], "hi": -iv["lo"]}
    for d in cmp["differences"]:
        if (d["a"], d["b"]) == (a, b):
            return d["difference"]
        if (d["a"], d["b"]) == (b, a):
            iv = d["difference"]
            return {**iv, "estimate": -iv["estimate"], "lo": -iv["hi"], "hi": -iv["lo"]}
    return None
