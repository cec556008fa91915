"""A learnable expert by DAgger: an MLP of the state distilled from a scripted expert (issue 30).

    python -m spa_lite.embodied.experts distill --suite adroit --task relocate   # → data/experts/adroit/relocate/

Why: relocate's scripted expert (:class:`spa_lite.embodied.adroit.RelocateExpert`) meets the rule in 44 of 50
starts, but behaviour cloning of its demos — even the state ceiling, an MLP of the very state the script reads —
reaches 36.7 %: the script's IK and smooth switches are a function of the state that a 3 × 256 MLP fitted to 100
demos does not recover. A policy that *is* such an MLP, and succeeds, makes demos the state ceiling can clone.

How (DAgger, Ross, Gordon & Bagnell 2011, with the first round's demos DART-noised, Laskey et al. 2017):
  * round 0: ``teacher_episodes`` episodes of the script executing its action plus Gaussian noise σ on the
    normalised action, each visited state labelled with the script's clean action;
  * round r ≥ 1: ``episodes_per_round`` episodes of the round r − 1 student acting alone (no noise, no mixing),
    each visited state labelled by the script;
  * after every round the student is fitted afresh on all labelled states (MSE of ``tanh(mu(latent(s)))``
    against the label, Adam, ``epochs`` passes, batch 256, the state standardised by the data's mean and std)
    and scored on ``select_episodes`` selection starts (seeds disjoint from the demos', the card's evaluation's
    and every training episode's); the shipped student is the best round's (the first of equals).
The student has the shipped SAC actors' layout (:class:`~spa_lite.embodied.expert_actor.ExpertActor`, the
standardisation folded into its first layer), so the suite rolls it out as it rolls out pen's SAC actor. Every
round is checkpointed (labelled data, weights, the round's row) under ``work``; a killed run resumes at the
next round and the result is the same (CPU, one thread: each round's fit is seeded by its index).
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from spa_lite.embodied.expert_actor import (CURVE_SEED_BASE, DEFAULT_OUT, EVAL_SEED_BASE, MIN_SHIP_EPISODES,
                                            load_actor, run_policy)
from spa_lite.utils.validate import check_range

DAGGER_SEED_BASE = 3_500_000  # round r's episode k: seed 3.5e6 + 10_000·r + k (disjoint from demos, evaluation, SAC)


@dataclass(frozen=True)
class DaggerSettings:
    """The distillation's settings (recorded in the card; the shipped actor's bytes name the expert)."""

    rounds: int = 16  # fits in all: round 0 on the teacher's episodes, then one per batch of student episodes
    teacher_episodes: int = 100
    episodes_per_round: int = 50
    sigma: float = 0.05  # DART σ on the normalised action in round 0 (the teacher's own DART σ)
    epochs: int = 50
    batch_size: int = 256
    lr: float = 1e-3
    hidden: tuple[int, ...] = (256, 256)  # the shipped SAC actors' net_arch
    select_episodes: int = 50
    seed: int = 0

    def check(self) -> "DaggerSettings":
        check_range("rounds", self.rounds, 1, 200, integer=True)
        check_range("teacher_episodes", self.teacher_episodes, 1, integer=True)
        check_range("episodes_per_round", self.episodes_per_round, 1, integer=True)
        check_range("sigma", self.sigma, 0.0, 1.0)
        check_range("epochs", self.epochs, 1, integer=True)
        check_range("batch_size", self.batch_size, 1, integer=True)
        check_range("lr", self.lr, 1e-6, 1.0)
        check_range("select_episodes", self.select_episodes, 1, integer=True)
        check_range("seed", self.seed, 0, integer=True)
        if not self.hidden or any(int(h) < 1 for h in self.hidden):
            raise ValueError(f"hidden={self.hidden!r}: allowed: one or more positive layer widths")
        return self


def labelled_episode(env, teacher, seed: int, act=None, sigma: float = 0.0) -> tuple[np.ndarray, np.ndarray, bool]:
    """One episode from ``seed``: ``act`` (state → action; None: the teacher, plus DART noise σ) drives it, the
    teacher labels every visited state. → (states [T, S], labels [T, A], success by the protocol's rule)."""
    s = env.reset(int(seed))
    rng = np.random.default_rng([int(seed), 0xDA27])
    states, labels, done = [], [], False
    while not done:
        label = teacher.act(s)
        a = label if act is None else act(s)
        if act is None and sigma > 0:
            a = a + rng.standard_normal(a.shape) * sigma
        states.append(s)
        labels.append(label)
        s, _, done, _ = env.step(a)
    return np.stack(states).astype(np.float32), np.stack(labels).astype(np.float32), bool(env.success())


def fit_student(states: np.ndarray, labels: np.ndarray, st: DaggerSettings, round_: int) -> dict:
    """A fresh student fitted on all labelled states; → its weights in the SAC actor's layout
    (``latent_pi.{0,2,...}``, ``mu``; the standardisation folded into ``latent_pi.0``) and the last epoch's loss."""
    import torch

    torch.manual_seed(10_000 * st.seed + round_)
    x, y = torch.as_tensor(states), torch.as_tensor(labels)
    mean, std = x.mean(0), x.std(0) + 1e-3
    sizes = [x.shape[1], *map(int, st.hidden)]
    layers: list = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [torch.nn.Linear(a, b), torch.nn.ReLU()]
    latent, mu = torch.nn.Sequential(*layers), torch.nn.Linear(sizes[-1], y.shape[1])
    params = [*latent.parameters(), *mu.parameters()]
    opt = torch.optim.Adam(params, lr=st.lr)
    g = torch.Generator().manual_seed(10_000 * st.seed + round_)
    xs = (x - mean) / std
    for _ in range(st.epochs):
        perm, total = torch.randperm(len(x), generator=g), 0.0
        for i in range(0, len(x), st.batch_size):
            b = perm[i:i + st.batch_size]
            loss = ((torch.tanh(mu(latent(xs[b]))) - y[b]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(b)
    with torch.no_grad():  # fold the standardisation into the first layer: W (s - m) / d + c = (W / d) s + c - W m / d
        w, c = latent[0].weight / std, latent[0].bias - (latent[0].weight / std) @ mean
        latent[0].weight.copy_(w)
        latent[0].bias.copy_(c)
    state = {f"latent_pi.{k}": v.detach().clone() for k, v in latent.state_dict().items()}
    state.update({f"mu.{k}": v.detach().clone() for k, v in mu.state_dict().items()})
    return {"state_dict": state, "loss": total / len(x)}


def _actor(blob: dict):
    from spa_lite.embodied.expert_actor import ExpertActor

    return ExpertActor(blob["state_dict"], blob["meta"])


def success_rate(env, policy, seeds) -> float:
    """The share of ``seeds`` whose episode of ``policy`` meets the protocol's success rule."""
    return float(run_policy(env, policy, seeds)["success"].mean())


def distill(task: str, settings: DaggerSettings = DaggerSettings(), work="results/experts", progress: bool = True
            ) -> dict:
    """Run (or resume) the DAgger distillation of ``task``'s scripted expert; → the best round's actor blob
    (``state_dict``, ``meta``) with ``rounds`` (one row per round) and ``cpu_s``."""
    import pandas as pd
    import torch

    from spa_lite.embodied.adroit import AdroitEnv, RelocateExpert, resolve_adroit_task
    from spa_lite.utils.io import atomic_path, atomic_torch_save, atomic_write_csv, atomic_write_json, read_json, \
        safe_torch_load
    from spa_lite.utils.progress import progress as tqdm

    st = settings.check()
    t = resolve_adroit_task(task)
    if t.name != "relocate":
        raise ValueError(f"task={t.name!r}: DAgger distils a scripted expert; allowed: 'relocate' (pen's expert is "
                         f"SAC: python -m spa_lite.embodied.experts train --suite adroit --task pen)")
    torch.set_num_threads(1)
    wd = Path(work) / "adroit" / f"{t.name}-dagger"
    wd.mkdir(parents=True, exist_ok=True)
    meta_p, data_p, rounds_p = wd / "meta.json", wd / "data.npz", wd / "rounds.csv"
    if meta_p.exists():
        meta = read_json(meta_p)
        if meta["settings"] != _jsonable(st):
            raise ValueError(f"work={str(work)!r}: {wd} holds a distillation with other settings "
                             f"({meta['settings']}); allowed: the same settings, or move {wd} away")
        with np.load(data_p, allow_pickle=False) as z:
            states, labels, origin = z["states"], z["labels"], z["round"]
        rows = pd.read_csv(rounds_p).to_dict("records")
    else:
        meta = {"task": t.name, "settings": _jsonable(st), "cpu_s": 0.0, "rounds_done": 0}
        states = labels = origin = None
        rows = []
    cpu0, base = time.process_time(), meta["cpu_s"]
    select = [CURVE_SEED_BASE + k for k in range(st.select_episodes)]
    ameta = {"suite": "adroit", "task": t.name, "net_arch": [int(h) for h in st.hidden], "squash": "tanh",
             "algorithm": "DAgger"}
    with AdroitEnv(t) as env:
        teacher = RelocateExpert(env)
        ameta.update(state_dim=env.state_dim, action_dim=env.action_dim)
        bar = tqdm(total=st.rounds, initial=meta["rounds_done"], desc=f"DAgger {t.name}", disable=not progress)
        for r in range(meta["rounds_done"], st.rounds):
            seeds = [DAGGER_SEED_BASE + 10_000 * r + k for k in range(st.teacher_episodes if r == 0 else
                                                                        st.episodes_per_round)]
            act = None if r == 0 else _actor(safe_torch_load(wd / f"round{r - 1:03d}.pt", "student"))
            new = [labelled_episode(env, teacher, s, act, st.sigma if r == 0 else 0.0) for s in seeds]
            s_new = np.concatenate([e[0] for e in new])
            l_new = np.concatenate([e[1] for e in new])
            states = s_new if states is None else np.concatenate([states, s_new])
            labels = l_new if labels is None else np.concatenate([labels, l_new])
            origin = np.full(len(s_new), r) if origin is None else np.concatenate([origin, np.full(len(s_new), r)])
            fit = fit_student(states, labels, st, r)
            blob = {"state_dict": fit["state_dict"], "meta": {**ameta, "round": r}}
            rate = success_rate(env, _actor(blob), select)
            rows.append({"round": r, "episodes": len(seeds), "acting": "teacher + DART" if r == 0 else "student",
                         "acting_success": float(np.mean([e[2] for e in new])), "samples": int(len(states)),
                         "loss": round(fit["loss"], 6), "select_success": rate,
                         "cpu_s": round(base + time.process_time() - cpu0, 1)})
            atomic_torch_save(blob, wd / f"round{r:03d}.pt")
            with atomic_path(data_p) as tmp, open(tmp, "wb") as f:
                np.savez(f, states=states, labels=labels, round=origin)
            atomic_write_csv(rounds_p, pd.DataFrame(rows))
            meta.update(rounds_done=r + 1, cpu_s=rows[-1]["cpu_s"])
            atomic_write_json(meta_p, meta)  # last: the count never runs ahead of the files it counts
            bar.update(1)
            bar.set_postfix(select=f"{rate:.0%}")
        bar.close()
    best = max(rows, key=lambda row: row["select_success"])  # the first of equals
    blob = safe_torch_load(wd / f"round{int(best['round']):03d}.pt", "student")
    return {**blob, "rounds": rows, "best_round": int(best["round"]), "cpu_s": meta["cpu_s"], "settings": meta["settings"]}


def ship_distilled(task: str, result: dict, out=None, episodes: int = 50) -> dict:
    """Write the distilled student (``result`` of :func:`distill`) to ``<out>/adroit/<task>/``: ``actor.pt``,
    ``card.json`` (settings, every round, the evaluation over ``episodes`` starts seeded as every card's, and the
    teacher's own success on the same starts), ``curve.csv`` (the rounds) and ``curve.png``."""
    import pandas as pd

    from spa_lite.embodied.adroit import AdroitEnv, RelocateExpert, resolve_adroit_task
    from spa_lite.utils.env import environment_info, package_versions
    from spa_lite.utils.io import atomic_torch_save, atomic_write_csv, atomic_write_json

    t = resolve_adroit_task(task)
    check_range("episodes", episodes, MIN_SHIP_EPISODES, integer=True)
    od = Path(DEFAULT_OUT if out is None else out) / "adroit" / t.name
    od.mkdir(parents=True, exist_ok=True)
    atomic_torch_save({"state_dict": result["state_dict"], "meta": result["meta"]}, od / "actor.pt")
    actor = load_actor("adroit", t.name, out)
    t0 = time.process_time()
    starts = [EVAL_SEED_BASE + k for k in range(episodes)]
    with AdroitEnv(t) as env:
        ev = run_policy(env, actor, starts)
        teacher = success_rate(env, RelocateExpert(env).act, starts)
    rets, rows = ev["returns"], result["rounds"]
    env = environment_info()
    card = {
        "suite": "adroit", "task": t.name, "cortexbench_env": t.cortexbench,
        "algorithm": "DAgger (an MLP of the state distilled from the scripted RelocateExpert)",
        "state": f"gymnasium-robotics {t.gym_id} observation ({result['meta']['state_dim']}-D), float32",
        "gym_id": t.gym_id, "horizon": t.horizon, "success_rule": f"goal held > {t.success_steps} steps",
        "teacher": "spa_lite.embodied.adroit.RelocateExpert (RelocateScript defaults, clean actions as labels)",
        "dagger": result["settings"], "net_arch": result["meta"]["net_arch"], "best_round": result["best_round"],
        "rounds": rows, "steps": int(sum(r["episodes"] for r in rows) * t.horizon),
        "cpu_s": round(float(result["cpu_s"]), 1),
        "evaluation": {"episodes": episodes, "seeds": f"{EVAL_SEED_BASE} + k", "deterministic": True,
                       "return_mean": round(float(rets.mean()), 2), "return_std": round(float(rets.std()), 2),
                       "return_min": round(float(rets.min()), 2), "return_max": round(float(rets.max()), 2),
                       "returns": [round(float(r), 2) for r in rets],
                       "success_rate": round(float(ev["success"].mean()), 4), "successes": int(ev["success"].sum()),
                       "teacher_success_rate": round(teacher, 4), "cpu_s": round(time.process_time() - t0, 1)},
        "versions": package_versions(("mujoco", "torch", "numpy", "gymnasium", "gymnasium-robotics")),
        "python": env.get("python"), "platform": env.get("platform"), "time_utc": env.get("time_utc"),
        "git_commit": env.get("git_commit"),
    }
    atomic_write_json(od / "card.json", card)
    curve = pd.DataFrame(rows)
    atomic_write_csv(od / "curve.csv", curve)
    rounds_figure(curve, od / "curve.png", f"DAgger student, adroit {t.name}: round {result['best_round']} shipped\n"
                                           f"{ev['success'].mean():.0%} of {episodes} evaluation starts (the script: "
                                           f"{teacher:.0%})")
    print(f"[experts] shipped the DAgger {t.name} student (round {result['best_round']}): success "
          f"{ev['success'].mean():.0%} over {episodes} starts, the script {teacher:.0%} → {od}", flush=True)
    return card


def rounds_figure(curve, path: Path, title: str) -> None:
    """Success per DAgger round: the selection starts (the student after the round's fit) and the episodes the
    round added (the teacher with DART noise in round 0, then the previous student)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from spa_lite.utils.io import atomic_path

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    ax.plot(curve["round"], 100 * curve["select_success"], marker="o", ms=4, label="student after the round's fit "
            "(selection starts)")
    ax.plot(curve["round"], 100 * curve["acting_success"], marker="s", ms=3, ls="--", color="#c0392b",
            label="the round's new episodes (round 0: the script + DART)")
    ax.set_xlabel("DAgger round")
    ax.set_ylabel("success % (goal held > 25 steps)")
    ax.set_ylim(-3, 103)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def _jsonable(st: DaggerSettings) -> dict:
    d = asdict(st)
    d["hidden"] = [int(h) for h in d["hidden"]]
    return d


__all__ = ["DaggerSettings", "DAGGER_SEED_BASE", "labelled_episode", "fit_student", "success_rate", "distill",
           "ship_distilled", "rounds_figure"]
