"""Scripted-expert demonstrations for Meta-World, rendered from a fixed camera and cached.

VC-1 trains on 25 demonstrations per Meta-World task. Ours come from metaworld 3.1.1's
scripted experts (``metaworld.policies.ENV_POLICY_MAP``), run for the whole ``horizon``
(success does not end a Meta-World episode, and VC-1 scores success at the final step,
so the policy must also learn to *stay* successful). Actions are clipped to [-1, 1] (the
experts can exceed the action box); only episodes that succeed by the same criterion the
evaluation uses (``success="final"``: ``info['success']`` at the last step, or ``"any"``)
are kept.

Episode seeds: demonstration ``k`` of ``seed`` uses episode seed ``1_000_000 + 10_000·seed + k``
(skipping failures), disjoint from the evaluation seeds ``100 + e``, ``200 + e``, ``300 + e``.

Cache: one ``.npz`` per attempted episode under
``data/demos/<task>-<camera>-<size>px-h<horizon>-s<seed>-<hash>/`` (atomic writes), so an
interrupted collection resumes and asking for more demos extends the same folder.
Each file holds ``frames`` uint8 [T, H, W, 3] (the frame *before* each action; absent
when ``pixels=False``), ``obs`` float32 [T, 39], ``proprio`` float32 [T, 4] (``obs[:4]``:
hand xyz + gripper opening), ``actions`` float32 [T, 4] and ``success`` bool [T].
"""
from __future__ import annotations

import dataclasses
import functools
import io
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from spa_lite.utils.progress import progress as tqdm

from spa_lite.embodied.cli_flags import DEMO_ROOT as _DEMO_ROOT
from spa_lite.embodied.envs import CAMERAS, PixelRenderer, make_env, reset_env
from spa_lite.embodied.tasks import resolve_task, short_name
from spa_lite.utils.io import atomic_write_bytes, atomic_write_json
from spa_lite.utils.hashing import json_digest
from spa_lite.utils.validate import check_choice, check_range

DEMO_ROOT = Path(_DEMO_ROOT)  # one home: spa_lite.embodied.cli_flags (the CLIs' --demo-root default)
DEMO_SEED_BASE = 1_000_000  # demo episode seeds start here (evaluation uses 100..~1300)
MAX_PATH_LENGTH = 500  # metaworld v3 truncates at 500 steps and raises past it
Success = Literal["final", "any"]


@dataclass
class DemoConfig:
    """What a set of demonstrations is (everything that changes the data is in the cache key)."""

    task: str = "button-press-topdown"  # Meta-World task, with or without -v3
    n_demos: int = 25  # successful demonstrations to keep (VC-1 Meta-World: 25)
    size: int = 64  # rendered square side in px (the encoder's input size)
    camera: str = "top_cap2"  # camera name (see spa_lite.embodied.envs.CAMERAS)
    horizon: int = 500  # steps per demonstration (the env's 500 by default)
    seed: int = 0  # demo seed family (episode seeds 1e6 + 1e4·seed + k)
    success: Success = "final"  # which success keeps a demo: at the last step (VC-1) or any step
    pixels: bool = True  # render frames (False: state only, for privileged-state BC)
    fast_render: bool = True  # no shadows/reflections/multisampling (same for demos and eval)
    max_attempts_factor: int = 4  # give up after n_demos·factor failed+kept episodes

    def __post_init__(self) -> None:
        self.task = short_name(self.task)
        check_range("n_demos", self.n_demos, 1, integer=True)
        check_range("size", self.size, 8, 1024, integer=True)
        check_choice("camera", self.camera, CAMERAS)
        check_range("horizon", self.horizon, 1, MAX_PATH_LENGTH, integer=True)
        check_range("seed", self.seed, 0, 99, integer=True)
        check_choice("success", self.success, ("final", "any"))
        check_range("max_attempts_factor", self.max_attempts_factor, 1, integer=True)

    def cache_key(self) -> str:
        d = dataclasses.asdict(self)
        for k in ("n_demos", "max_attempts_factor"):  # more demos extend the same folder
            d.pop(k)
        h = json_digest(d, "sha1", 8)
        return f"{self.task}-{self.camera}-{self.size}px-h{self.horizon}-s{self.seed}-{h}"


def expert_policy(task: str):
    from metaworld.policies import ENV_POLICY_MAP

    return ENV_POLICY_MAP[resolve_task(task)]()


def episode_succeeded(success: np.ndarray, mode: Success) -> bool:
    """VC-1 scores ``success[-1]``; ``"any"`` counts success at any step."""
    return bool(success[-1]) if mode == "final" else bool(np.any(success))


def run_expert_episode(env, expert, episode_seed: int, horizon: int, renderer: PixelRenderer | None = None) -> dict:
    """One expert episode from ``reset_env(env, episode_seed)``; arrays of length ``horizon``."""
    obs = reset_env(env, episode_seed)
    frames, o_s, a_s, s_s = [], [], [], []
    for _ in range(horizon):
        if renderer is not None:
            frames.append(renderer.render(env.data))
        with warnings.catch_warnings():  # "Constant(s) may be too high": we clip ourselves
            warnings.simplefilter("ignore", UserWarning)
            a = np.clip(expert.get_action(obs), -1.0, 1.0).astype(np.float32)
        o_s.append(obs.astype(np.float32))
        a_s.append(a)
        obs, _, _, _, info = env.step(a)
        s_s.append(bool(info["success"]))
    out = {"obs": np.stack(o_s), "actions": np.stack(a_s), "success": np.array(s_s, dtype=bool)}
    out["proprio"] = out["obs"][:, :4].copy()
    if renderer is not None:
        out["frames"] = np.stack(frames)  # [T, H, W, 3]
    return out


def _save_npz(path: Path, arrays: dict) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


@functools.lru_cache(maxsize=None)
def source_text(*objs) -> str:
    """The source of ``objs`` as this process first read it (the experts' ids hash it). ``inspect.getsource``
    reads the file as it is on disk, with the line numbers of the code loaded at import: an edit made to the file
    during a run shifted a running process's text, so one comparison's pairs carried two ids for the same expert.
    The suites prime it at import, so a process keeps the text of the code it runs."""
    import inspect

    return "".join(inspect.getsource(o) for o in objs)


def save_episode_arrays(path, demos: list[dict], steps: tuple[str, ...], scalars) -> None:
    """Demonstration episodes → one compressed ``.npz`` (atomic, its folder made): each of ``steps`` that the
    first demo has, stacked [n, T, ...]; each of ``scalars`` (one value per episode) as [n]. The suites' demo
    caches (DMControl, Adroit, Franka Kitchen) share it; :func:`load_episode_arrays` reads it back. A per-step
    array whose length differs across episodes (an Adroit pen episode ends when the pen drops) is zero-padded to
    the longest, each episode's length kept in ``_length_<key>`` and cut back on loading (the arrays of one
    episode may differ from each other, e.g. TriFinger keeps T + 1 states for T actions)."""
    arrays = {}
    for k in (k for k in steps if k in demos[0]):
        xs = [np.asarray(d[k]) for d in demos]
        lengths = np.array([len(x) for x in xs])
        if len(set(lengths.tolist())) > 1:
            out = np.zeros((len(xs), int(lengths.max()), *xs[0].shape[1:]), dtype=xs[0].dtype)
            for i, x in enumerate(xs):
                out[i, : len(x)] = x
            arrays[k], arrays[f"_length_{k}"] = out, lengths
        else:
            arrays[k] = np.stack(xs)
    arrays.update({k: np.array([d[k] for d in demos]) for k in scalars})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _save_npz(path, arrays)


def load_episode_arrays(path, steps: tuple[str, ...], scalars: dict) -> list[dict]:
    """:func:`save_episode_arrays`' file → the episodes: the ``steps`` arrays it holds, and each of ``scalars``
    converted by its type (``{"episode_seed": int, ...}``)."""
    with np.load(path) as z:
        a = {k: z[k] for k in z.files}
    keys = [k for k in steps if k in a]
    n = len(a["episode_seed"])
    cut = {k: a.get(f"_length_{k}", [None] * n) for k in keys}
    return [{**{k: a[k][i][: cut[k][i]] for k in keys}, **{k: typ(a[k][i]) for k, typ in scalars.items()}}
            for i in range(n)]


def collect_demos(cfg: DemoConfig, root: str | Path = DEMO_ROOT, progress: bool = True) -> Path:
    """Collect (or reuse) ``cfg.n_demos`` successful demos; returns the cache folder."""
    folder = Path(root) / cfg.cache_key()
    folder.mkdir(parents=True, exist_ok=True)
    meta = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("n_demos", "max_attempts_factor")}
    atomic_write_json(folder / "config.json", meta)
    base = DEMO_SEED_BASE + 10_000 * cfg.seed
    max_attempts = cfg.n_demos * cfg.max_attempts_factor
    env = renderer = expert = None
    kept = 0
    bar = tqdm(total=cfg.n_demos, desc=f"demos {cfg.task}", disable=not progress, leave=False)
    try:
        for k in range(max_attempts):
            if kept >= cfg.n_demos:
                break
            ep_seed = base + k
            ok_path, fail_path = folder / f"ep_{ep_seed}.npz", folder / f"failed_{ep_seed}.json"
            if ok_path.exists():
                kept += 1
                bar.update(1)
                continue
            if fail_path.exists():
                continue
            if env is None:
                env = make_env(cfg.task, seed=0)
                expert = expert_policy(cfg.task)
                renderer = PixelRenderer(env, cfg.size, cfg.camera, fast=cfg.fast_render) if cfg.pixels else None
            ep = run_expert_episode(env, expert, ep_seed, cfg.horizon, renderer)
            if episode_succeeded(ep["success"], cfg.success):
                _save_npz(ok_path, ep)
                kept += 1
                bar.update(1)
            else:
                atomic_write_json(fail_path, {"episode_seed": ep_seed, "success_any": bool(ep["success"].any())})
    finally:
        bar.close()
        if renderer is not None:
            renderer.close()
        if env is not None:
            env.close()
    if kept < cfg.n_demos:
        raise RuntimeError(f"the {cfg.task} expert succeeded in only {kept} of {max_attempts} episodes "
                           f"(success={cfg.success!r}, horizon={cfg.horizon}); n_demos={cfg.n_demos} not reached")
    return folder


def load_demos(cfg: DemoConfig, root: str | Path = DEMO_ROOT, progress: bool = True) -> list[dict]:
    """The first ``cfg.n_demos`` successful demos (collected if missing), in seed order.

    Each item: ``obs`` [T, 39], ``proprio`` [T, 4], ``actions`` [T, 4], ``success`` [T],
    ``frames`` [T, H, W, 3] uint8 (if ``cfg.pixels``) and ``episode_seed``.
    """
    folder = collect_demos(cfg, root, progress=progress)
    files = sorted(folder.glob("ep_*.npz"), key=lambda p: int(p.stem.split("_")[1]))[: cfg.n_demos]
    out = []
    for f in files:
        with np.load(f) as z:
            d = {k: z[k] for k in z.files}
        d["episode_seed"] = int(f.stem.split("_")[1])
        out.append(d)
    return out


__all__ = ["DemoConfig", "DEMO_ROOT", "DEMO_SEED_BASE", "MAX_PATH_LENGTH", "expert_policy", "episode_succeeded",
           "run_expert_episode", "collect_demos", "load_demos"]
