"""The resumable (task, seed) record store every embodied evaluation writes through (issue 28).

An evaluation of one method trains a policy per (task, training seed) and rolls it out; each finished unit is
one JSON record, written atomically under ``<out>/pairs/``:

- ``<task>__seed<seed>.json`` (Meta-World, the diffusion policy, the CortexBench suites);
- ``<task>__<view>__seed<seed>.json`` where a task is scored per camera view (Franka Kitchen).

A record holds the parameters it depends on (``params``) and their :func:`~spa_lite.utils.hashing.params_hash`
(``params_hash``). A rerun reads the finished records and does only the rest; a record written under other
parameters stops the run, naming the folder, rather than mixing two experiments in one table. The parameters
may differ per task (a CortexBench record depends on its own task's expert only, so adding a task to a finished
run resumes it).

Beside the store, what every engine shares: the training seeds (:func:`parse_seeds`), VC-1's episode seeds
(:func:`episode_seeds`), a method's name from its encoder spec (:func:`method_name`) and the frozen encoder with
its render size and weight fingerprint (:func:`frozen_encoder`), the rollout workers started on first use
(:class:`LazyPool`), and the train-then-roll-out step of the behaviour-cloning engines: the epochs a policy is
kept at (:func:`snapshot_epochs`) and the rollouts of each kept snapshot, scored by the last epoch or the running
maximum (:func:`score_snapshots`).

:func:`run_units` is the one resumable loop of the behaviour-cloning engines (Meta-World's
:func:`~spa_lite.embodied.runner.run_embodied`, the CortexBench suites' :func:`~spa_lite.embodied.cortexbench_eval.run_suite`
and Franka Kitchen's :func:`~spa_lite.embodied.kitchen_eval.run_kitchen`): for each unit (a task, or a task and
the views one training serves) the finished records are read, the seeds still to run are trained together, every
kept snapshot is rolled out and scored, and each seed's record is written as soon as it is done. What differs per
suite — its demos and dataset, its rollout, its record — comes in as a :class:`Prepared` unit.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

from spa_lite.embodied.bc import BCConfig, check_image_size, encoder_fingerprint, train_policies
from spa_lite.embodied.envs import check_gl
from spa_lite.utils.hashing import params_hash
from spa_lite.utils.io import atomic_write_json, read_json
from spa_lite.utils.progress import progress as tqdm


class PairStore:
    """The ``pairs/`` records of one method's evaluation in ``out``.

    ``params``: the parameters every record depends on, or ``task → parameters``."""

    def __init__(self, out: str | Path, params: dict | Callable[[str], dict]):
        self.out = Path(out)
        self._params = params

    def params(self, task: str | None = None) -> dict:
        """The parameters of ``task``'s records (per-task parameters need the task)."""
        if callable(self._params):
            if task is None:
                raise ValueError("this evaluation's parameters differ per task: name the task")
            return self._params(task)
        return self._params

    def hash(self, task: str) -> str:
        return params_hash(self.params(task))

    def path(self, task: str, seed: int, view: str | None = None) -> Path:
        name = f"{task}__seed{seed}.json" if view is None else f"{task}__{view}__seed{seed}.json"
        return self.out / "pairs" / name

    def exists(self, task: str, seed: int, view: str | None = None) -> bool:
        return self.path(task, seed, view).exists()

    def load(self, task: str, seed: int, view: str | None = None) -> dict | None:
        """The finished record, or None; a record of other parameters raises ValueError naming the folder."""
        p = self.path(task, seed, view)
        if not p.exists():
            return None
        done = read_json(p)
        if done.get("params_hash") != self.hash(task):
            raise ValueError(f"out_dir={str(self.out)!r} holds {p.name} from different parameters "
                             f"({done.get('params')}); use a new out_dir")
        return done

    def split(self, task: str, seeds: Iterable[int], views: Iterable[str | None] = (None,)
              ) -> tuple[dict[tuple, dict], list[int]]:
        """``(done, todo)``: the finished records of ``task`` keyed ``(task, seed)`` (or ``(task, view, seed)``
        with views), and the seeds still to run. A seed is finished when every view's record exists."""
        views = list(views)
        done, todo = {}, []
        for seed in seeds:
            if all(self.exists(task, seed, v) for v in views):
                for v in views:
                    done[(task, seed) if v is None else (task, v, seed)] = self.load(task, seed, v)
            else:
                todo.append(seed)
        return done, todo

    def stamp(self, task: str) -> dict:
        """``{"params", "params_hash"}`` for a new record of ``task``."""
        return {"params": self.params(task), "params_hash": self.hash(task)}

    def save(self, task: str, seed: int, record: dict, view: str | None = None) -> dict:
        """Write ``record`` atomically (it must carry this store's ``params_hash`` for ``task``)."""
        if record.get("params_hash") != self.hash(task):
            raise ValueError(f"record for task={task!r} seed={seed} does not carry this evaluation's params_hash")
        atomic_write_json(self.path(task, seed, view), record)
        return record


# ----------------------------------------------------------------------------- what every engine shares

def parse_seeds(seeds) -> list[int]:
    """``"100,200,300"`` or a list of ints → list of distinct non-negative ints."""
    if isinstance(seeds, str):
        try:
            items = [int(s) for s in seeds.split(",") if s.strip()]
        except ValueError:
            raise ValueError(f"seeds={seeds!r} must be comma-separated integers, e.g. '100,200,300'") from None
    elif isinstance(seeds, int) and not isinstance(seeds, bool):
        items = [seeds]
    elif isinstance(seeds, (list, tuple)) and all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        items = list(seeds)
    else:
        raise ValueError(f"seeds={seeds!r} must be comma-separated integers or a list of ints, e.g. [100, 200, 300]")
    if not items or any(s < 0 for s in items) or len(set(items)) != len(items):
        raise ValueError(f"seeds={seeds!r} must be a non-empty list of distinct non-negative integers")
    return items


def method_name(encoder: str) -> str:
    """``"random:tiny"`` → ``"random-tiny"``; ``runs/spa_tiny`` → ``"spa_tiny"``;
    ``"control:pixels8"`` → ``"control-pixels8"`` (as the probe's control of that name); a readout suffix
    stays in the name: ``"zoo:mae-tiny-5k@grid:2"`` → ``"zoo-mae-tiny-5k@grid2"``."""
    from spa_lite.model.registry import method_name as name_of

    return name_of(encoder)


def frozen_encoder(spec: str | None, device: str, size: int | None) -> tuple:
    """An evaluation's frozen feature encoder, its render size and its weight fingerprint:
    ``(encoder, size, fingerprint)``. Checks the GL backend and that ``size`` (default: the encoder's
    ``img_size``) is a multiple of its patch. ``spec=None`` (a policy without images: the state ceiling,
    a blind control) → ``(None, size or 64, None)``."""
    if spec is None:
        return None, size or 64, None
    from spa_lite.embodied.controls import load_feature_encoder

    check_gl()
    encoder = load_feature_encoder(spec).to(device)
    size = size or encoder.config.img_size
    check_image_size(encoder, size)
    return encoder, size, encoder_fingerprint(encoder)


def episode_seeds(seed: int, episodes: int) -> list[int]:
    """VC-1: episode ``e`` of training seed ``seed`` starts from episode seed ``seed + e``."""
    return [seed + e for e in range(episodes)]


class LazyPool:
    """An evaluation's rollout (and BC training) workers: started by the first :meth:`get` (no processes while
    every record is already finished), none at all for ``workers`` <= 1, closed and joined on exit."""

    def __init__(self, workers: int) -> None:
        self.workers = int(workers)
        self.pool = None

    def get(self):
        """The worker pool (started now if it is not yet), or None for one process."""
        if self.pool is None and self.workers > 1:
            from spa_lite.embodied.rollout import make_pool

            self.pool = make_pool(self.workers)
        return self.pool

    def __enter__(self) -> "LazyPool":
        return self

    def __exit__(self, *exc) -> None:
        if self.pool is not None:
            self.pool.close()
            self.pool.join()
            self.pool = None


def snapshot_epochs(epochs: int, eval_every: int) -> list[int]:
    """The epochs before the last at which a policy is kept for evaluation (VC-1: every 5); none for 0."""
    return list(range(eval_every, epochs, eval_every)) if eval_every else []


def score_snapshots(trained: list[dict], seeds: list[int], episodes: int, roll_out: Callable[..., list[dict]],
                    value: Callable[[list[dict]], float], score: str, label: str) -> Iterator[dict[str, Any]]:
    """Roll out every kept snapshot of each trained policy and pick the scored one, one training seed at a time.

    ``trained``: :func:`~spa_lite.embodied.bc.train_policies`' output for ``seeds``; ``roll_out(policy_config,
    policy_state, episode_seeds, desc)`` → the episodes' outcomes; ``value(outcomes)`` → the number the running
    maximum compares (successes, mean score). Yields per seed, in order, ``{"seed", "train", "curve", "best",
    "wall_s"}``: ``curve`` has one ``{"epoch", "value", "episodes"}`` per snapshot (epoch order, the last epoch
    last), ``best`` is the last epoch's (``score="last"``) or the first of the highest (``"max"``), and
    ``wall_s`` the rollouts' seconds. A caller writes each seed's record as it comes, so an interrupted run
    keeps every finished seed."""
    for seed, tr in zip(seeds, trained):
        t0 = time.time()
        eps = episode_seeds(seed, episodes)
        curve = []
        for epoch in sorted(tr["states"]):
            res = roll_out(tr["policy_config"], tr["states"][epoch], eps, f"{label} s{seed} ep{epoch}")
            curve.append({"epoch": epoch, "value": value(res), "episodes": res})
        best = max(curve, key=lambda c: c["value"]) if score == "max" else curve[-1]
        yield {"seed": seed, "train": tr, "curve": curve, "best": best, "wall_s": round(time.time() - t0, 2)}


@dataclass
class Prepared:
    """One unit made ready by its suite: the BC dataset, and how its policies are rolled out and recorded."""

    x: Any  # inputs [N, F]
    y: Any  # actions [N, A]
    bc: BCConfig
    keep_epochs: list[int]  # the snapshots kept before the last epoch (snapshot_epochs)
    roll_out: Callable[..., list[dict]]  # (policy_config, policy_state, episode seeds, desc, pool) → outcomes
    value: Callable[[list[dict]], float]  # outcomes → what the running maximum compares
    record: Callable[[dict, Any], dict]  # (score_snapshots' item, view) → the record, stamped by the store
    label: str  # the unit in bars and timings
    train_desc: str  # the training bar (the seeds trained are appended)


def run_units(store: PairStore, units: Sequence[tuple[str, Sequence[str] | None]], seeds: list[int], episodes: int,
              score: str, workers: int, prepare: Callable[[str, Any], Prepared], *, device: str = "cpu",
              progress: bool = True, desc: str = "tasks", close: Callable[[], None] = lambda: None,
              loaded: Callable[[tuple, dict], dict] | None = None, timings: dict | None = None) -> dict[tuple, dict]:
    """Every unit's records, finished ones read and the rest run (resumable); keyed ``(task, seed)``, or
    ``(task, view, seed)`` for a unit with views.

    ``units``: ``(task, views)``, ``views`` None for a suite without a view dimension, else the views one training
    serves (a record per view). ``prepare(task, views)`` → the unit's :class:`Prepared` (called only when a seed
    is left to run). ``loaded(key, record)`` → a finished record as the engine uses it (an upgrade, or a refusal).
    ``close()`` runs when the loop ends (this process's cached envs). ``timings`` gets each run unit's seconds."""
    pairs: dict[tuple, dict] = {}
    with LazyPool(workers) as lazy:
        try:
            for task, views in tqdm(list(units), desc=desc, disable=not progress):
                vs = list(views) if views is not None else [None]
                done, todo = store.split(task, seeds, vs)
                pairs.update({k: loaded(k, v) for k, v in done.items()} if loaded else done)
                if not todo:
                    continue
                t0 = time.time()
                p = prepare(task, views)
                prepared_s = time.time() - t0
                pool = lazy.get()  # started once, after the first unit's demos (not in any unit's timing)
                t1 = time.time()
                trained = train_policies(p.x, p.y, p.bc, todo, keep_epochs=p.keep_epochs, pool=pool,
                                         progress=progress, desc=f"{p.train_desc} seeds {todo}", device=device)
                if timings is not None:
                    timings[f"{p.label}/prepare_s"] = round(prepared_s, 2)
                    timings[f"{p.label}/bc_s"] = round(time.time() - t1, 2)

                def roll_out(policy_config, policy_state, eps, bar, p=p, pool=pool):
                    return p.roll_out(policy_config, policy_state, eps, bar, pool)

                for r in score_snapshots(trained, todo, episodes, roll_out, p.value, score, p.label):
                    for v in vs:
                        key = (task, r["seed"]) if v is None else (task, v, r["seed"])
                        pairs[key] = store.save(task, r["seed"], p.record(r, v), view=v)
        finally:
            close()
    return pairs


__all__ = ["PairStore", "Prepared", "run_units", "parse_seeds", "method_name", "frozen_encoder", "episode_seeds", "LazyPool",
           "snapshot_epochs", "score_snapshots"]
