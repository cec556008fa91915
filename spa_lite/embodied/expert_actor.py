"""A shipped state-based expert: its folder (``data/experts/<suite>/<task>/``) and its deterministic SAC
actor, read without SB3. The suites (:mod:`spa_lite.embodied.dmc`, :mod:`spa_lite.embodied.adroit`) roll it
out; :mod:`spa_lite.embodied.experts` trains and ships it."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from spa_lite.utils.paths import REPO_ROOT

DEFAULT_OUT = REPO_ROOT / "data" / "experts"  # the shipped experts, wherever the process runs (notebooks: notebooks/)
EVAL_SEED_BASE = 2_000_000  # a card's evaluation: episode k uses seed 2e6 + k (disjoint from demos' 1e6 + ... and BC's 100 + k)
CURVE_SEED_BASE = 2_500_000  # a learning curve's (or a selection's) starts: the same episodes each time
MIN_SHIP_EPISODES = 20  # a card evaluates at least this many episodes


def actor_path(suite: str, task_name: str, out=None) -> Path:
    """``<out>/<suite>/<task>/actor.pt`` of a resolved task name."""
    return Path(DEFAULT_OUT if out is None else out) / suite / task_name / "actor.pt"


class ExpertActor:
    """The deterministic SAC actor, ``tanh(mu(latent_pi(s)))``, from ``actor.pt`` (no SB3 needed)."""

    def __init__(self, state: dict, meta: dict) -> None:
        import torch

        self.meta = meta
        sizes = [meta["state_dim"], *meta["net_arch"]]
        layers: list = []
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            layers += [torch.nn.Linear(a, b), torch.nn.ReLU()]
        self.latent = torch.nn.Sequential(*layers)
        self.mu = torch.nn.Linear(sizes[-1], meta["action_dim"])
        self.latent.load_state_dict({k[len("latent_pi."):]: v for k, v in state.items() if k.startswith("latent_pi.")})
        self.mu.load_state_dict({k[len("mu."):]: v for k, v in state.items() if k.startswith("mu.")})
        self.latent.eval()
        self.mu.eval()

    def __call__(self, s) -> np.ndarray:
        import torch

        with torch.no_grad():
            x = torch.as_tensor(np.asarray(s, dtype=np.float32)).reshape(-1, self.meta["state_dim"])
            a = torch.tanh(self.mu(self.latent(x)))
        return a.numpy().reshape(-1, self.meta["action_dim"]).squeeze(0).astype(np.float32)


def load_actor(suite: str, task_name: str, out=None) -> ExpertActor:
    """The shipped actor of a resolved task name; read with ``weights_only=True``."""
    from spa_lite.utils.io import safe_torch_load

    path = actor_path(suite, task_name, out)
    if not path.exists():
        raise FileNotFoundError(f"no shipped expert for suite={suite!r} task={task_name!r}: {path} is missing "
                                f"(train one: python -m spa_lite.embodied.experts train --suite {suite} "
                                f"--task {task_name})")
    blob = safe_torch_load(path, "expert")
    return ExpertActor(blob["state_dict"], blob["meta"])


def run_policy(env, policy, seeds, progress: bool = False, desc: str = "evaluate", reset=None, extra=None) -> dict:
    """Deterministic episodes of ``policy`` (state → action) in ``env``, one from each seed: ``returns`` (float
    [episodes]) and, where the env scores success (Adroit: CortexBench's rule), ``success`` and ``dropped`` (bool
    [episodes], the last step's ``info["dropped"]``). ``reset(seed)``, if given, runs after each env reset (a
    lookahead expert seeds its search); ``extra()``, if given, is read after each episode, and each of its keys
    becomes an array [episodes] of the output."""
    from spa_lite.utils.progress import progress as tqdm

    rets, succ, drop, more = [], [], [], {}
    for seed in tqdm(list(seeds), desc=desc, disable=not progress, leave=False):
        s, done, ret, info = env.reset(int(seed)), False, 0.0, {}
        if reset is not None:
            reset(int(seed))
        while not done:
            s, r, done, info = env.step(policy(s))
            ret += r
        rets.append(ret)
        if hasattr(env, "success"):
            succ.append(bool(env.success()))
            drop.append(bool(info.get("dropped", False)))
        for k, v in (extra() if extra is not None else {}).items():
            more.setdefault(k, []).append(v)
    out = {"returns": np.array(rets), **{k: np.array(v) for k, v in more.items()}}
    if succ:
        out.update(success=np.array(succ), dropped=np.array(drop))
    return out


__all__ = ["DEFAULT_OUT", "EVAL_SEED_BASE", "CURVE_SEED_BASE", "MIN_SHIP_EPISODES", "ExpertActor", "actor_path", "load_actor",
           "run_policy"]
