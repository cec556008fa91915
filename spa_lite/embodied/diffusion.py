"""Meta-World with a Diffusion Policy on frozen [CLS] features (SPA paper Sec. 4 / Appendix, "Meta-World").

The paper evaluates 48 Meta-World tasks with a Diffusion Policy (Chi et al. 2023) on the frozen
encoder's [CLS] feature, "adhering to the setup of" 3D Diffusion Policy (DP3, Ze et al. 2024):
10 demonstrations per task (single-task training), 20 evaluation rollouts, seeds 100, 200, 300.
Everything else is unstated; this module follows Diffusion Policy's / DP3's Meta-World settings
and says so field by field (:class:`DiffusionPolicyConfig`, :class:`DPEvalConfig`).

Policy (from Diffusion Policy, CNN variant, ``obs_as_global_cond``): a 1-D temporal convolutional
U-Net over the action sequence [pred_horizon, 4] predicts the noise (``prediction_type="epsilon"``,
DP's default; DP3's Meta-World config predicts the sample, ``"sample"`` is allowed). Each residual
block is FiLM-conditioned on ``[sinusoidal timestep embedding → MLP, flattened observations]``;
the observations are the last ``obs_horizon`` frames' frozen [CLS] features followed by the 4
proprioceptive dims ``obs[:4]`` (hand xyz + gripper, the kit's VC-1 pipeline's proprio; DP3 uses a
9-D agent_pos of end-effector and finger positions). Channel sizes are small for the CPU
(``down_dims=(64, 128, 256)`` instead of DP3's 512/1024/2048). ``network="mlp"`` is a conditional MLP
over the flattened action sequence, the sinusoidal step embedding and the observations (ours, not DP's):
on one shared CPU core a U-Net training step (batch 128) took ~260 ms and a 10-step DDIM plan ~75 ms,
the MLP's ~10 ms and ~4 ms, so the CPU budgets (``smoke``, ``default``) use the MLP and ``paper`` the U-Net.

Horizons and schedules (DP3's Meta-World config): observation horizon 2, prediction horizon 4,
3 action steps executed per plan (receding horizon); 100 training timesteps, ``squaredcos_cap_v2``
betas, ``clip_sample=True``; DDPM noise for training (``diffusers.DDPMScheduler.add_noise``), DDIM
with 10 inference steps and eta 0 for sampling (``diffusers.DDIMScheduler``; ``set_alpha_to_one``,
``steps_offset=0``). Optimiser AdamW lr 1e-4, betas (0.95, 0.999), weight decay 1e-6, cosine
schedule after 500 warm-up steps, batch 128, EMA of the weights (power 0.75, max decay 0.9999) used
for evaluation. Only the noise schedulers come from ``diffusers`` (imported lazily: ~2–3 s, no
network access, no weights).

Data (Diffusion Policy's sequence sampler): every window of ``pred_horizon`` consecutive steps of a
demonstration, starting from ``-(obs_horizon - 1)`` to ``T - pred_horizon + action_horizon - 1``; steps
before the start / after the end repeat the first / last step (edge padding). A window's conditioning
is its first ``obs_horizon`` observations, its target all ``pred_horizon`` actions; at execution the
actions ``[obs_horizon - 1, obs_horizon - 1 + action_horizon)`` are run. Actions are scaled to [-1, 1]
per dimension from the training set's min/max (DP's "limits" normaliser); observations are z-scored
(our choice for high-dimensional frozen features; ``obs_norm="limits"`` is DP's).

Evaluation (DP3's MetaworldRunner): episodes of 200 steps (DP3's ``episode_length``); an episode
succeeds when ``info['success']`` holds at **any** step (DP3: ``is_success = is_success or
info['success']``), unlike the kit's VC-1 protocol, which scores the final step of a 500-step episode
(:mod:`spa_lite.embodied.rollout`). Since nothing after the first success changes the score, an episode
stops there (``stop_on_success``). Demonstrations: the kit's scripted experts
(:mod:`spa_lite.embodied.demos`), 200 steps, kept when they succeed at any step (DP3 also requires
>= 5 successful steps; not enforced here). Episode seeds ``seed + e`` and training seeds 100, 200, 300
(the kit's VC-1 convention); the DDIM noise of episode ``e`` is drawn from ``torch.Generator`` seeded
with its episode seed, so results do not depend on the number of workers.

Output of :func:`run_dp_metaworld` (the layout of :func:`spa_lite.embodied.runner.run_embodied`):
``pairs/<task>__seed<seed>.json`` per finished (task, seed), written atomically (a rerun skips them;
different parameters raise), ``results.csv`` (long format, suite ``metaworld-dp``), ``episodes.csv``
and ``result.json``. Budgets (:data:`DP_BUDGETS`): ``smoke`` (reach, 2 demos, 2 rollouts, 3 epochs),
``default`` (:data:`DP_DEFAULT_TASKS`: 8 tasks spanning Seo et al.'s easy / medium / hard / very-hard groups;
10 demos, 10 rollouts, seeds 100/200/300, MLP, 100 epochs; ~25–50 min on the shared 2-core machine) and
``paper`` (the 48 tasks, 10 demos, 20 rollouts, seeds 100/200/300, U-Net, 3000 epochs; GPU-sized).

Layout (issue 28, by concern): the tasks, their groups and the paper's numbers in :mod:`spa_lite.embodied.dp_tasks`;
the policy (config, data windows, networks, training) in :mod:`spa_lite.embodied.policies.diffusion`; rolling a
trained policy out in :mod:`spa_lite.embodied.dp_rollout`; here the budgets, the evaluation of one encoder, the
comparison and the CLI (every name of the three re-exported).
"""
from __future__ import annotations

import copy
import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from spa_lite.embodied.bc import demo_embeddings, encoder_fingerprint
from spa_lite.embodied.budgets import Budget, budget_power, check_seed_spacing
from spa_lite.embodied.cli_flags import ReadoutFlags, RunFlags, SizeFlags, given, out_dir, run_cli
from spa_lite.embodied.demos import DEMO_ROOT, MAX_PATH_LENGTH, DemoConfig, load_demos
from spa_lite.embodied.envs import CAMERAS
from spa_lite.embodied.results import episode_frame, result_row, task_means, to_frame
from spa_lite.embodied.engine import LazyPool, PairStore, episode_seeds, frozen_encoder, method_name, parse_seeds
from spa_lite.utils.seed import PAPER_SEEDS
from spa_lite.embodied.stats import method_intervals
from spa_lite.utils.device import resolve_device
from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_csv, atomic_write_json, read_json
from spa_lite.utils.progress import progress as tqdm
from spa_lite.utils.validate import check_bool, check_choice, check_range

# the tasks and the paper's numbers (dp_tasks), the policy (policies.diffusion) and its rollouts (dp_rollout); re-exported
from spa_lite.embodied.dp_tasks import (  # noqa: F401  (re-exported)
    DIFFICULTY, DIFFICULTY_GROUPS, DP_CEILING, DP_DEFAULT_TASKS, DP_HORIZON, DP_METAWORLD_TASKS, STATE, SUITE, TASK_ALIASES,
    paper_dp_means, paper_task_name, parse_dp_tasks)
from spa_lite.embodied.policies.diffusion import (  # noqa: F401  (re-exported)
    NETWORKS, DiffusionPolicyConfig, window_indices, cut_windows, episode_observations, dp_dataset, Normalizer,
    ConditionalUnet1D, ConditionalMLP, DiffusionPolicy, ema_decay, train_diffusion_policy, policy_state, policy_from_state)


from spa_lite.embodied.dp_rollout import (  # noqa: F401  (re-exported)
    DPRolloutSpec, close_dp_cached, rollout_dp_episode, run_dp_episodes, run_dp_one)


# ---------------------------------------------------------------------------------------------------------- budgets

DPBudget = Budget  # the one budget concept (spa_lite.embodied.budgets); NETWORKS and the horizon are checked by
# DPEvalConfig / the DP config a budget builds


DP_BUDGETS: dict[str, Budget] = {
    "smoke": Budget("smoke", tasks=("reach",), demos=2, episodes=2, seeds=(100,), epochs=3, horizon=80, network="mlp",
                    purpose="checks that the pipeline runs (well under a minute); resolves nothing"),
    "default": Budget("default", tasks=DP_DEFAULT_TASKS, demos=10, episodes=10, seeds=PAPER_SEEDS, epochs=100, horizon=DP_HORIZON, network="mlp",
                      purpose="8 tasks across the easy/medium/hard/very-hard groups with the paper's 10 demos and "
                              "seeds, 10 rollouts, the conditional MLP and 100 epochs: measured 50-95 s per (task, "
                              "seed) + 40-80 s of demos per task on the shared 2-core machine, so ~25-50 min"),
    "paper": Budget("paper", tasks=DP_METAWORLD_TASKS, demos=10, episodes=20, seeds=PAPER_SEEDS, epochs=3000, horizon=DP_HORIZON, network="unet",
                    purpose="the paper's 48 tasks, 10 demos, 20 rollouts, seeds 100/200/300 with Diffusion Policy's "
                            "U-Net and DP3's 3000 epochs (GPU-sized: days on a CPU core)"),
}


def get_dp_budget(budget: str | Budget) -> Budget:
    if isinstance(budget, Budget):
        return budget
    check_choice("budget", budget, list(DP_BUDGETS))
    return DP_BUDGETS[budget]


# ---------------------------------------------------------------------------------------------------------- evaluation

@dataclass
class DPEvalConfig:
    """A Diffusion-Policy Meta-World evaluation of one frozen encoder (the paper's 48-task benchmark)."""

    encoder: str = "random:tiny"  # run folder, checkpoint, "random:<preset>[:<seed>]", "control:pixels8"; "state": the ceiling
    method: str | None = None  # name in the results (default: from the encoder spec)
    tasks: list[str] = field(default_factory=lambda: list(DP_DEFAULT_TASKS))  # names, "dp48" or "dp-default"
    demos: int = 10  # successful expert demonstrations per task (paper / DP3: 10)
    episodes: int = 20  # evaluation rollouts per (task, seed) (paper / DP3: 20)
    seeds: list[int] = field(default_factory=lambda: list(PAPER_SEEDS))  # training seeds (paper: 100, 200, 300)
    horizon: int = DP_HORIZON  # steps per demo and per evaluation episode (DP3: 200)
    size: int | None = None  # rendered side in px (None: the encoder's img_size)
    camera: str = "top_cap2"  # the kit's VC-1 camera (DP3 renders corner2; the paper does not say)
    proprio: bool = True  # append obs[:4] to the [CLS] feature (the kit's VC-1 pipeline; DP3: 9-D agent_pos)
    policy: DiffusionPolicyConfig = field(default_factory=DiffusionPolicyConfig)  # its seed is set per training seed
    stop_on_success: bool = True  # end an episode at its first success (the any-step score cannot change)
    demo_seed: int = 0  # demonstration seed family (spa_lite.embodied.demos)
    workers: int = 1  # rollout processes (spawn; 1 = in-process)
    fast_render: bool = True  # no shadows/reflections/multisampling (demos and rollouts alike)
    budget: str = "custom"  # label only: the named budget the sizes came from
    device: str = "cpu"  # where the encoder runs and the policy trains; not part of a result's identity

    def __post_init__(self) -> None:
        if not isinstance(self.encoder, str) or not self.encoder:
            raise ValueError(f"encoder={self.encoder!r} must be an encoder spec string (run folder, checkpoint, "
                             f"'random:<preset>[:<seed>]' or 'control:pixels8')")
        self.tasks = parse_dp_tasks(self.tasks)
        self.seeds = parse_seeds(self.seeds)
        check_range("demos", self.demos, 1, integer=True)
        check_range("episodes", self.episodes, 1, integer=True)
        check_range("horizon", self.horizon, 1, MAX_PATH_LENGTH, integer=True)
        if self.size is not None:
            check_range("size", self.size, 8, 1024, integer=True)
        check_choice("camera", self.camera, CAMERAS)
        check_bool("proprio", self.proprio)
        check_bool("stop_on_success", self.stop_on_success)
        if isinstance(self.policy, dict):
            self.policy = DiffusionPolicyConfig(**self.policy)
        if not isinstance(self.policy, DiffusionPolicyConfig):
            raise ValueError(f"policy={self.policy!r} must be a DiffusionPolicyConfig or a dict of its fields")
        check_range("demo_seed", self.demo_seed, 0, 99, integer=True)
        check_range("workers", self.workers, 1, 64, integer=True)
        self.device = str(resolve_device(self.device))
        if self.method is None:
            self.method = DP_CEILING if self.encoder == STATE else "dp-" + method_name(self.encoder)
        check_seed_spacing(self.seeds, self.episodes)
        if max(self.seeds) + self.episodes > 1_000_000:
            raise ValueError(f"seeds + episodes must stay below the demo seeds (1e6); got seeds={self.seeds}")

    def pair_params(self) -> dict:
        """What defines every (task, seed) result: all but tasks, seeds, workers, budget, device and the
        policy's seed (set per training seed)."""
        d = dataclasses.asdict(self)
        for k in ("tasks", "seeds", "workers", "budget", "device"):
            d.pop(k)
        d["policy"] = {k: v for k, v in self.policy.as_dict().items() if k != "seed"}
        return d

    def note(self) -> str:
        return (f"success at any step; diffusion policy (DDIM {self.policy.num_inference_steps} steps, EMA "
                f"{'on' if self.policy.ema else 'off'}), last epoch ({self.policy.epochs}); {self.episodes} episodes; "
                f"{self.demos} demos; horizon {self.horizon}")


def _demo_config(cfg: DPEvalConfig, task: str, size: int, pixels: bool) -> DemoConfig:
    return DemoConfig(task=task, n_demos=cfg.demos, size=size, camera=cfg.camera, horizon=cfg.horizon,
                      seed=cfg.demo_seed, success="any", pixels=pixels, fast_render=cfg.fast_render)


def _check_dp_demos(cfg: DPEvalConfig, tasks, size: int, demo_root) -> None:
    """Can the expert give ``cfg.demos`` demos of every task at ``cfg.horizon``? Answered from state-only
    episodes (no rendering; the same episodes, so the same successes) before anything is rendered."""
    from spa_lite.embodied.runner import check_expert_demos

    check_expert_demos([_demo_config(cfg, task, size, pixels=False) for task in tasks], demo_root)


def run_dp(cfg: DPEvalConfig, out_dir: str | Path, demo_root: str | Path = DEMO_ROOT,
           progress: bool = True) -> pd.DataFrame:
    """Evaluate ``cfg`` into ``out_dir`` (resumable per (task, seed)); returns the long-format results."""
    out = Path(out_dir)
    # the ceiling sees the 39-D state: no renderer, no encoder
    encoder, size, fp_before = frozen_encoder(None if cfg.encoder == STATE else cfg.encoder, cfg.device, cfg.size)
    store = PairStore(out, {**cfg.pair_params(), "size": size})
    pairs: dict[tuple[str, int], dict] = {}
    todo_tasks: dict[str, list[int]] = {}
    for task in cfg.tasks:
        done, todo = store.split(task, cfg.seeds)
        pairs.update(done)
        if todo:
            todo_tasks[task] = todo
    _check_dp_demos(cfg, list(todo_tasks), size, demo_root)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    with LazyPool(cfg.workers) as workers:
        try:
            for task in tqdm(list(todo_tasks), desc=f"dp tasks [{cfg.method}]", disable=not progress):
                t0 = time.time()
                dcfg = _demo_config(cfg, task, size, pixels=encoder is not None)
                demos = load_demos(dcfg, root=demo_root, progress=progress)
                emb = None
                if encoder is not None:
                    cache = Path(demo_root) / dcfg.cache_key() / f"features_{fp_before}.pt"
                    emb = demo_embeddings(encoder, demos, cache=cache, progress=progress)
                data = dp_dataset(demos, emb, cfg.policy, proprio=cfg.proprio)
                timings[f"{task}/demos_features_s"] = round(time.time() - t0, 2)
                pool = workers.get()
                for seed in todo_tasks[task]:
                    t1 = time.time()
                    pcfg = dataclasses.replace(cfg.policy, seed=int(seed))
                    policy, losses = train_diffusion_policy(data, pcfg, progress=progress, device=cfg.device)
                    train_s = time.time() - t1
                    t2 = time.time()
                    spec = DPRolloutSpec(task=task, policy=policy_state(policy),
                                         encoder=cfg.encoder if encoder is not None else None, size=size,
                                         camera=cfg.camera, horizon=cfg.horizon, proprio=cfg.proprio,
                                         stop_on_success=cfg.stop_on_success, fast_render=cfg.fast_render,
                                         device=cfg.device if pool is None else "cpu")
                    eps = run_dp_episodes(spec, episode_seeds(seed, cfg.episodes), pool=pool, progress=progress,
                                          desc=f"{task} s{seed}")
                    successes = sum(r["success_any"] for r in eps)
                    row = result_row(task, cfg.method, seed, successes, cfg.episodes, note=cfg.note())
                    row["suite"] = SUITE
                    record = {"row": row, **store.stamp(task), "difficulty": DIFFICULTY.get(task),
                              "train_loss": losses, "episodes": eps, "train_s": round(train_s, 2),
                              "rollout_s": round(time.time() - t2, 2), "windows": int(data["obs_windows"].shape[0]),
                              "demo_seeds": [int(d["episode_seed"]) for d in demos], "environment": environment_info()}
                    pairs[(task, seed)] = store.save(task, seed, record)
                    timings[f"{task}/seed{seed}_train_s"] = record["train_s"]
                    timings[f"{task}/seed{seed}_rollout_s"] = record["rollout_s"]
        finally:
            close_dp_cached()
    unchanged = encoder is None or encoder_fingerprint(encoder) == fp_before
    if not unchanged:
        raise RuntimeError("the encoder's weights changed during the evaluation (it must stay frozen)")
    order = [(t, s) for t in cfg.tasks for s in cfg.seeds]
    df = to_frame([pairs[k]["row"] for k in order])
    eps = episode_frame(cfg.method, {k: pairs[k]["episodes"] for k in order}, success_key="success_any")
    atomic_write_csv(out / "results.csv", df)
    atomic_write_csv(out / "episodes.csv", eps)
    means = task_means(df)
    iv = method_intervals(eps)[cfg.method]
    groups = {g: float(df[df["task"].map(DIFFICULTY) == g]["value"].mean())
              for g in DIFFICULTY_GROUPS if (df["task"].map(DIFFICULTY) == g).any()}
    atomic_write_json(out / "result.json", {
        "method": cfg.method, "suite": SUITE, "budget": cfg.budget, "score_rule": "success at any step; last epoch",
        "params": {**store.params(), "tasks": cfg.tasks, "seeds": cfg.seeds, "workers": cfg.workers, "device": cfg.device},
        "per_task_mean": {r.task: {"mean": r.mean, "std": r.std, "seeds": int(r.seeds)}
                          for r in means.itertuples() if r.method == cfg.method},
        "per_group_mean": groups,
        "interval": {"tasks": {t: v.as_dict() for t, v in iv["tasks"].items()}, "mean": iv["mean"].as_dict(),
                     "method": "two-level bootstrap: training seeds, then episodes within a seed; tasks "
                               "resampled separately (spa_lite.embodied.stats)"},
        "power": budget_power(episodes=cfg.episodes, seeds=len(cfg.seeds), tasks=len(cfg.tasks)),
        "episode_seeds": {str(s): episode_seeds(s, cfg.episodes) for s in cfg.seeds},
        "encoder_fingerprint": fp_before, "encoder_unchanged": unchanged, "timings": timings,
        "environment": environment_info()})
    return df


def run_dp_metaworld(encoder: str = "random:tiny", tasks=None, out: str | Path = "results/dp_metaworld",
                     budget: str | Budget = "default", demo_root: str | Path = DEMO_ROOT, progress: bool = True,
                     **overrides) -> pd.DataFrame:
    """The paper's Meta-World Diffusion-Policy benchmark for one frozen ``encoder`` into ``out``.

    ``budget`` (``smoke``, ``default``, ``paper``; :data:`DP_BUDGETS`) sets tasks, demos, episodes, seeds,
    horizon and the policy's network and epochs; ``tasks`` and any :class:`DPEvalConfig` field in ``overrides``
    win. ``policy``: a dict of :class:`DiffusionPolicyConfig` fields (merged over the budget's network and
    epochs) or a :class:`DiffusionPolicyConfig` (used as it is); ``epochs=`` wins over both.
    Resumable: finished (task, seed) files in ``out/pairs`` are kept.
    """
    b = get_dp_budget(budget)
    sizes = b.config()
    epochs = overrides.pop("epochs", None)
    pol = overrides.pop("policy", None)
    unknown = set(overrides) - {f.name for f in dataclasses.fields(DPEvalConfig)}
    if unknown:
        raise ValueError(f"unknown option(s) {sorted(unknown)}; allowed: epochs and "
                         f"{sorted(f.name for f in dataclasses.fields(DPEvalConfig) if f.name != 'budget')}")
    base = {"network": b.network, "epochs": b.epochs}
    if pol is None:
        pcfg = DiffusionPolicyConfig(**base)
    elif isinstance(pol, dict):
        pcfg = DiffusionPolicyConfig(**{**base, **pol})
    elif isinstance(pol, DiffusionPolicyConfig):
        pcfg = pol  # taken as it is: the budget's network and epochs do not apply
    else:
        raise ValueError(f"policy={pol!r} must be a DiffusionPolicyConfig or a dict of its fields")
    if epochs is not None:
        pcfg = dataclasses.replace(pcfg, epochs=epochs)
    given = {k for k in sizes if k in overrides} | ({"epochs"} if epochs is not None else set()) | \
        ({"tasks"} if tasks is not None else set()) | ({"policy"} if pol is not None else set())
    label = b.name if not given else f"{b.name}+" + ",".join(sorted(given))
    kw = {**{k: v for k, v in sizes.items() if k not in ("epochs", "network")}, **overrides, "budget": label,
          "policy": pcfg, "encoder": encoder}
    if tasks is not None:
        kw["tasks"] = tasks
    return run_dp(DPEvalConfig(**kw), out, demo_root=demo_root, progress=progress)


def run_dp_comparison(encoders, out_dir: str | Path = "results/dp_metaworld", budget: str = "default",
                      tasks=None, demo_root: str | Path = DEMO_ROOT, progress: bool = True, n_boot: int = 2000,
                      ceiling: bool = True, **overrides):
    """Several frozen encoders on one DP budget, each into ``out_dir/<method>`` (resumable), then the intervals
    and paired differences of :func:`spa_lite.embodied.compare.summarize` over them (the same demos and episode
    seeds for every encoder: the paired design), with the privileged-state ceiling (``ceiling``: the same policy on
    the 39-D state, the same demos and episodes). Every config is built, hence checked, before the first run.
    Returns a :class:`spa_lite.embodied.compare.Comparison`; ``out_dir/result.json`` holds its summary."""
    from spa_lite.embodied.compare import Comparison, check_encoders, run_methods, summarize

    encoders = [encoders] if isinstance(encoders, str) else list(encoders)
    if not encoders:
        raise ValueError("encoders=[] must name at least one encoder")
    names = ["dp-" + method_name(e) for e in encoders]
    if len(set(names)) != len(names):
        raise ValueError(f"encoders={encoders!r} give duplicate method names {names}")
    check_encoders(encoders, [overrides["size"]] if overrides.get("size") else ())
    out = Path(out_dir)
    t0 = time.time()
    runs = list(zip(encoders, names)) + ([(STATE, DP_CEILING)] if ceiling else [])
    df, ep, walls = run_methods([(m, lambda d, e=e: run_dp_metaworld(e, tasks, d, budget, demo_root=demo_root,
                                                                     progress=progress, **copy.deepcopy(overrides)))
                                 for e, m in runs], out)
    summary = summarize(ep, df, names, DP_CEILING if ceiling else None, n_boot=n_boot)
    summary["ceiling_label"] = "state ceiling (privileged 39-D state, same diffusion policy)"
    seeds = {m: {p.name.split("__")[0]: read_json(p)["demo_seeds"] for p in sorted((out / m / "pairs").glob("*.json"))}
             for _, m in runs}  # per task, from the pairs: the demos each method trained on
    from spa_lite.paper.metrics import benchmark_means, mean_rank

    ranks = mean_rank(df[df["method"] != DP_CEILING])  # among the encoders (the paper ranks its methods per task)
    summary["benchmark_means"] = {r.method: {"mean": float(r.mean), "std": float(r.std), "runs": "seed",
                                             "mean_rank": float(ranks.get(r.method, float("nan")))}
                                  for r in benchmark_means(df).itertuples()}
    summary["paper_benchmark_means"] = {r.method: {"mean": float(r.mean), "std": float(r.std), "tasks": int(r.n_tasks)}
                                        for r in paper_dp_means(sorted(set(df["task"]))).itertuples()}
    summary.update({"benchmark": "metaworld", "suite": SUITE, "budget": str(budget), "tasks": sorted(set(df["task"])),
                    "paired_design": {"same_demo_seeds": all(v == next(iter(seeds.values())) for v in seeds.values())},
                    "wall_s": {**walls, "total": round(time.time() - t0, 1)}, "environment": environment_info()})
    atomic_write_json(out / "result.json", summary)
    return Comparison(df, ep, summary)


@dataclass
class DPCLIArgs(RunFlags, SizeFlags, ReadoutFlags):
    """The flags of ``python -m spa_lite.embodied.diffusion``: the shared embodied flags
    (:mod:`spa_lite.embodied.cli_flags`) and the diffusion policy's own; each size left unset is the budget's."""

    encoder: str | None = None
    """one encoder spec (unset: random:tiny); or --encoders"""
    encoders: tuple[str, ...] | None = None
    """several encoder specs, space-separated: a paired comparison, each into OUT/<method>"""
    no_ceiling: bool = False
    """with --encoders: leave out the state ceiling"""
    tasks: str | None = None
    """comma-separated tasks, 'dp48' or 'dp-default' (unset: the budget's)"""
    out: str | None = None
    """output folder (unset: results/dp_metaworld/BUDGET)"""
    epochs: int | None = None
    """policy training epochs (unset: the budget's)"""
    workers: int = 1
    """rollout processes (one: the denoising loop is the cost, not the simulator)"""


def main(argv: list[str] | None = None) -> int:
    """``python -m spa_lite.embodied.diffusion --encoder random:tiny --budget default --out OUT``."""

    def body(a: DPCLIArgs) -> int:
        from spa_lite.embodied.controls import readout_specs

        kw = given(a, ("demos", "episodes", "seeds", "epochs", "horizon", "size"))
        if a.encoders is not None and not a.encoders:
            raise ValueError("encoders=[]: --encoders needs at least one encoder spec (or give --encoder for one)")
        if a.encoder is not None and a.encoders:
            raise ValueError(f"encoder={a.encoder!r} and encoders={list(a.encoders)}: give one of --encoder (one "
                             f"encoder) or --encoders (a paired comparison), not both")
        out = out_dir(a, f"results/dp_metaworld/{a.budget}")
        encoders = readout_specs(list(a.encoders), a.readout) if a.encoders else None
        encoder = readout_specs([a.encoder or "random:tiny"], a.readout)[0]
        if encoders:
            from spa_lite.embodied.compare import comparison_table, difference_table

            cmp = run_dp_comparison(encoders, out, a.budget, a.tasks, demo_root=a.demo_root, workers=a.workers,
                                    device=a.device, ceiling=not a.no_ceiling, **kw)
            print(comparison_table(cmp.summary).to_string())
            print(difference_table(cmp.summary).to_string(index=False))
            return 0
        df = run_dp_metaworld(encoder, a.tasks, out, a.budget, demo_root=a.demo_root, workers=a.workers,
                              device=a.device, **kw)
        print(task_means(df).to_string(index=False))
        return 0

    return run_cli(DPCLIArgs, argv, "python -m spa_lite.embodied.diffusion",
                   "Meta-World with a Diffusion Policy on frozen [CLS] features", body)


__all__ = ["DP_METAWORLD_TASKS", "DP_DEFAULT_TASKS", "DIFFICULTY", "DP_BUDGETS", "DPBudget", "get_dp_budget",
           "parse_dp_tasks", "DiffusionPolicyConfig", "DiffusionPolicy", "ConditionalUnet1D", "ConditionalMLP",
           "Normalizer", "window_indices", "cut_windows", "episode_observations", "dp_dataset",
           "train_diffusion_policy", "ema_decay", "policy_state", "policy_from_state", "rollout_dp_episode",
           "DPRolloutSpec", "run_dp_one", "run_dp_episodes", "close_dp_cached", "DPEvalConfig", "run_dp",
           "run_dp_metaworld", "run_dp_comparison", "paper_dp_means", "STATE", "DP_CEILING", "paper_task_name", "SUITE", "DP_HORIZON", "DPCLIArgs", "main"]

if __name__ == "__main__":
    import sys

    sys.exit(main())
