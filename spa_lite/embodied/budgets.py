"""Named evaluation budgets, each with the difference it can resolve (a power calculation).

A Meta-World success rate is a binomial proportion: with ``n`` episodes per task its sd is
``sqrt(p(1 − p) / n)`` — 22 points at p = 0.5 and n = 5. Before spending hours on rollouts, the
kit says what a budget can tell apart: :func:`budget_power` asks
:func:`spa_lite.stats.binomial_power` for the smallest difference of the five-task mean
success rate between two encoders that a budget detects at α = 0.05 (two-sided) with power
0.8, and for the episodes per task a 10-point difference needs.

Assumptions, stated with every number: the ``trials`` of a task (episodes × training seeds)
are independent Bernoulli draws with rate ``p`` per task (default 0.5, the worst case, so the
numbers hold whatever the rates turn out to be; pass measured rates to sharpen them). Seed-to-
seed variation of the BC policy adds variance the binomial model leaves out, and pairing (the
same episode seeds for both encoders) removes some; after a run,
:func:`spa_lite.embodied.stats.resolvable_difference` gives the observed counterpart with both.

Budgets (wall times measured on the 2-core machine, see docs/speed.md):

- ``smoke`` — seconds; the committed notebook's size; resolves nothing.
- ``default`` — the study's embodied stage: random, MAE and SPA + the state ceiling on the
  five VC-1 tasks in ~20–25 min on 2 cores with 2 workers.
- ``paper`` — VC-1's 25 demos and horizon 500 with 5 seeds × 20 episodes per task (100
  trials), the issue's minimum for claims; hours on 2 cores.
"""
from __future__ import annotations

import math
from dataclasses import asdict

from spa_lite.stats import binomial_power
from spa_lite.utils.validate import check_choice, check_range

ALPHA = 0.05
POWER = 0.8
TARGET_DELTA = 0.10  # the difference (10 points) whose cost every budget states


def record_params(cfg, drop: tuple[str, ...], unless_set: dict | None = None) -> dict:
    """What one (task, seed) record of an evaluation config depends on: its fields but ``drop`` (the task lists,
    seeds, workers, budget label and device: where and how many, not what). The evaluators' ``pair_params``.

    ``unless_set``: fields added after records were written, each with its off value; such a field is in the
    parameters only when it differs from it, so every earlier record keeps its hash."""
    d = asdict(cfg)
    for k in drop:
        d.pop(k)
    for k, off in (unless_set or {}).items():
        if d[k] == off:
            d.pop(k)
    return d


def score_rule_text(score: str, eval_every, unit: str = "epochs", protocol: str = "VC-1") -> str:
    """Which evaluation a number is: ``"last epoch"`` or ``"max over evals every N epochs (VC-1)"`` (the text
    :func:`spa_lite.embodied.results.score_rule` reads back from a results frame's notes)."""
    if score == "last":
        return f"last {unit[:-1]}"
    every = eval_every if eval_every is not None else "the protocol's N"
    return f"max over evals every {every} {unit} ({protocol})"


def check_seed_spacing(seeds, episodes: int) -> None:
    """Episode seeds are ``seed + e`` (VC-1): two training seeds closer than ``episodes`` would
    share episodes, and the seeds → episodes nesting the intervals assume would break."""
    s = sorted(int(x) for x in seeds)
    if not s:
        raise ValueError(f"seeds={list(seeds)!r} must name at least one training seed")
    close = [(a, b) for a, b in zip(s, s[1:]) if b - a < episodes]
    if close:
        raise ValueError(f"seeds={list(seeds)!r} with episodes={episodes}: training seeds {close[0]} are closer than "
                         f"episodes, so their episode seeds (seed + e) overlap; space the seeds at least "
                         f"{episodes} apart (e.g. 100, 200, 300)")


# the sizes a budget may set, in the order its config() lists them
SIZE_ORDER = ("tasks", "views", "demos", "episodes", "seeds", "epochs", "steps", "eval_every", "score", "horizon",
              "network")


class Budget:
    """A named protocol size of an embodied evaluation, one concept for every suite (issue 28).

    ``demos``, ``episodes`` and ``seeds`` every suite has; the other sizes are the suite's own: ``tasks`` (the
    CortexBench suites, Kitchen, the diffusion policy), ``views`` (Kitchen), ``epochs`` (BC epochs; None: the
    suite protocol's per-task epochs), ``steps`` (Kitchen's BC steps), ``eval_every`` (0: the last epoch only;
    None: the protocol's period), ``score`` (last | max), ``horizon`` and ``network`` (the diffusion policy's).
    :meth:`config` gives exactly the evaluation-config fields the budget sets, so a config built from it (and
    its records' hashes) is what each suite's own budget class gave before they were merged.

        Budget("default", demos=10, episodes=5, seeds=(100, 200, 300), epochs=100, horizon=500, purpose="...")
    """

    __slots__ = ("name", "purpose", "_sizes")

    def __init__(self, name: str, *, demos: int, episodes: int, seeds, purpose: str = "", **sizes):
        unknown = sorted(set(sizes) - set(SIZE_ORDER))
        if unknown:
            raise ValueError(f"{unknown[0]}={sizes[unknown[0]]!r} is not a budget size; allowed: {', '.join(SIZE_ORDER)}")
        check_range("demos", demos, 1, integer=True)
        check_range("episodes", episodes, 1, integer=True)
        for k in ("epochs", "steps", "horizon"):
            if sizes.get(k) is not None:
                check_range(k, sizes[k], 1, integer=True)
        if sizes.get("eval_every") is not None:
            check_range("eval_every", sizes["eval_every"], 0, integer=True)
        if sizes.get("score") is not None:
            check_choice("score", sizes["score"], ("last", "max"))
        for k in ("tasks", "views"):
            if k in sizes and (not sizes[k] or not all(isinstance(t, str) and t for t in sizes[k])):
                raise ValueError(f"{k}={sizes[k]!r} must be a non-empty tuple of names")
        seeds = tuple(int(x) for x in seeds)
        check_seed_spacing(seeds, episodes)
        given = {**sizes, "demos": demos, "episodes": episodes, "seeds": seeds}
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "purpose", purpose)
        object.__setattr__(self, "_sizes", {k: tuple(given[k]) if k in ("tasks", "views") else given[k]
                                            for k in SIZE_ORDER if k in given})

    def __getattr__(self, k: str):
        sizes = object.__getattribute__(self, "_sizes")
        if k in sizes:
            return sizes[k]
        raise AttributeError(f"budget {self.name!r} has no size {k!r}; it sets {', '.join(sizes)}")

    def __setattr__(self, k, v):
        raise AttributeError("a Budget is immutable")

    def __reduce__(self):  # pickle / copy rebuild it through __init__ (its __setattr__ refuses)
        return (_rebuild_budget, (self.name, self.purpose, dict(self._sizes)))

    def __eq__(self, other) -> bool:
        return isinstance(other, Budget) and (self.name, self.purpose, self._sizes) == \
            (other.name, other.purpose, other._sizes)

    def __hash__(self) -> int:
        return hash((self.name, tuple(self._sizes)))

    def __repr__(self) -> str:
        return f"Budget({self.name!r}, " + ", ".join(f"{k}={v!r}" for k, v in self._sizes.items()) + ")"

    @property
    def sizes(self) -> tuple[str, ...]:
        """The names of the sizes this budget sets."""
        return tuple(self._sizes)

    @property
    def trials(self) -> int:
        """Evaluation episodes per task per encoder (episodes × seeds)."""
        return self.episodes * len(self.seeds)

    def config(self) -> dict:
        """The evaluation-config fields this budget sets (tuples as lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self._sizes.items()}

    def as_dict(self) -> dict:
        return {"name": self.name, **self.config(), "purpose": self.purpose, "trials": self.trials}


def _rebuild_budget(name: str, purpose: str, sizes: dict) -> Budget:
    return Budget(name, purpose=purpose, **sizes)


BUDGETS: dict[str, Budget] = {
    "smoke": Budget("smoke", demos=2, episodes=2, seeds=(100,), epochs=3, horizon=100,
                    purpose="checks that the pipeline runs (seconds); resolves nothing"),
    "default": Budget("default", demos=10, episodes=5, seeds=(100, 200, 300), epochs=100, horizon=500,
                      purpose="the full study's embodied stage; measured ~10 min per task and encoder on the "
                              "shared 2-core machine (2 workers, load ~3.5), so ~50 min per encoder"),
    "paper": Budget("paper", demos=25, episodes=20, seeds=(100, 200, 300, 400, 500), epochs=100, horizon=500,
                    purpose="VC-1's demos and horizon with 5 seeds x 20 episodes per task: the minimum for a claim"),
}


def get_budget(budget: str | Budget) -> Budget:
    """A :class:`Budget` by name (``smoke``, ``default``, ``paper``) or as given."""
    if isinstance(budget, Budget):
        return budget
    check_choice("budget", budget, list(BUDGETS))
    return BUDGETS[budget]


def budget_power(budget: str | Budget | None = None, tasks: int = 5, rates=None, episodes: int | None = None,
                 seeds: int | None = None, alpha: float = ALPHA, power: float = POWER,
                 target: float = TARGET_DELTA) -> dict:
    """What a budget resolves: ``{"trials", "delta_points", "sd_points", "trials_for_target",
    "episodes_for_target", ...}`` for the mean success rate over ``tasks`` tasks.

    Give a ``budget`` (name or :class:`Budget`) or ``episodes`` and ``seeds`` (counts).
    ``rates``: assumed success rate per task in [0, 1] (default 0.5 for every task, the worst
    case). ``episodes_for_target``: episodes per seed, at this budget's number of seeds, for a
    ``target`` difference (a fraction: 0.10 = 10 points).
    """
    if budget is not None:
        b = get_budget(budget)
        episodes, n_seeds, name = b.episodes, len(b.seeds), b.name
    else:
        if episodes is None or seeds is None:
            raise ValueError(f"give a budget or both episodes and seeds (got episodes={episodes!r}, seeds={seeds!r})")
        n_seeds, name = seeds, "custom"
    check_range("episodes", episodes, 1, integer=True)
    check_range("seeds", n_seeds, 1, integer=True)
    check_range("tasks", tasks, 1, integer=True)
    check_range("target", target, 0.0, 1.0, lo_inclusive=False)
    if rates is None:
        rates = [0.5] * tasks
    rates = [float(r) for r in rates]
    if len(rates) != tasks:
        raise ValueError(f"rates={rates!r} has {len(rates)} entries; give one per task (tasks={tasks})")
    trials = episodes * n_seeds
    res = binomial_power(rates, episodes=trials, alpha=alpha, power=power)
    need = binomial_power(rates, delta=target, alpha=alpha, power=power)
    return {"budget": name, "tasks": tasks, "episodes": episodes, "seeds": n_seeds, "trials": trials,
            "rates": rates, "alpha": alpha, "power": power, "delta_points": 100.0 * res["delta"],
            "sd_points": 100.0 * res["sd_difference"], "target_points": 100.0 * target,
            "trials_for_target": need["episodes"], "episodes_for_target": math.ceil(need["episodes"] / n_seeds),
            "model": "independent binomial trials per task (no seed variance, no pairing gain)"}


def power_line(p: dict) -> str:
    """One printed sentence for a :func:`budget_power` result."""
    rates = "p=0.5 per task (worst case)" if all(r == 0.5 for r in p["rates"]) else \
        "p=" + "/".join(f"{r:.2f}" for r in p["rates"])
    resolves = (f"must differ by >= {p['delta_points']:.1f} points to be resolved" if p["delta_points"] <= 100 else
                f"cannot be resolved at all (it would take {p['delta_points']:.0f} points)")
    return (f"budget {p['budget']}: {p['episodes']} episodes x {p['seeds']} seeds = {p['trials']} trials per task "
            f"per encoder; two encoders' {p['tasks']}-task mean success rates {resolves} "
            f"(alpha={p['alpha']:g} two-sided, power={p['power']:g}; {rates}); a {p['target_points']:.0f}-point "
            f"difference needs {p['trials_for_target']} trials per task "
            f"({p['episodes_for_target']} episodes x {p['seeds']} seeds)")


def power_table(tasks: int = 5, rates=None) -> list[dict]:
    """:func:`budget_power` of every named budget."""
    return [budget_power(name, tasks=tasks, rates=rates) for name in BUDGETS]


__all__ = ["Budget", "SIZE_ORDER", "record_params", "score_rule_text", "check_seed_spacing", "BUDGETS", "get_budget", "budget_power", "power_line", "power_table",
           "ALPHA", "POWER",
           "TARGET_DELTA"]
