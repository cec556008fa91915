"""Rolling out a trained diffusion policy on Meta-World: one receding-horizon episode, and the picklable spec a
rollout worker runs (:mod:`spa_lite.embodied.diffusion`)."""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import torch

from spa_lite.embodied.dp_tasks import DP_HORIZON
from spa_lite.embodied.envs import PixelRenderer, frames_to_tensor, reset_env
from spa_lite.embodied.policies.diffusion import DiffusionPolicy, episode_observations, policy_from_state
from spa_lite.embodied.rollout import cached_encoder, cached_env, close_cached, map_episodes
from spa_lite.utils.device import module_device

def rollout_dp_episode(policy: DiffusionPolicy, env, renderer: PixelRenderer | None, encoder, episode_seed: int,
                       horizon: int = DP_HORIZON, proprio: bool = True, stop_on_success: bool = True,
                       generator: torch.Generator | None = None) -> dict[str, Any]:
    """One receding-horizon episode: plan ``pred_horizon`` actions from the last ``obs_horizon`` observations,
    execute ``action_horizon`` of them, re-plan. Observations before the episode start repeat the first
    (Diffusion Policy's MultiStepWrapper). ``renderer``/``encoder`` None → the 39-D state is the observation.

    Success: ``info['success']`` at any step (DP3). With ``stop_on_success`` the episode ends at its first
    success (the any-step score cannot change after it); ``success_final`` is then None.
    """
    cfg = policy.cfg
    gen = generator if generator is not None else torch.Generator().manual_seed(int(episode_seed))
    obs = reset_env(env, episode_seed)

    @torch.no_grad()
    def observe(o: np.ndarray) -> torch.Tensor:
        if encoder is None:
            return torch.as_tensor(o, dtype=torch.float32)
        img = frames_to_tensor(renderer.render(env.data)[None]).to(module_device(encoder))
        e = encoder.forward_features(img)["cls"][0].float().cpu()
        return episode_observations(e[None], o[None], proprio)[0]

    first = observe(obs)
    hist = [first] * cfg.obs_horizon
    succ: list[bool] = []
    plans = 0
    t0 = time.time()
    while len(succ) < horizon and not (stop_on_success and any(succ)):
        actions = policy.act(torch.stack(hist), gen).numpy()  # [Ta, A]
        plans += 1
        ta = len(actions)
        for k, a in enumerate(actions):
            obs, _, _, _, info = env.step(np.clip(a, -1.0, 1.0).astype(np.float32))
            succ.append(bool(info["success"]))
            if len(succ) >= horizon or (stop_on_success and succ[-1]):
                break
            if ta - 1 - k < cfg.obs_horizon:  # only the last obs_horizon observations of a chunk are needed
                hist = hist[1:] + [observe(obs)]
    return {"episode_seed": int(episode_seed), "success_any": any(succ),
            "success_final": None if len(succ) < horizon else succ[-1],
            "first_success_step": int(np.argmax(succ)) if any(succ) else -1, "steps": len(succ), "plans": plans,
            "wall_s": round(time.time() - t0, 3)}


@dataclass
class DPRolloutSpec:
    """What a worker needs to roll out one trained policy (picklable)."""

    task: str
    policy: dict  # policy_state(...)
    encoder: str | None  # spec for load_feature_encoder; None → 39-D state observations
    size: int = 64
    camera: str = "top_cap2"
    horizon: int = DP_HORIZON
    proprio: bool = True
    stop_on_success: bool = True
    fast_render: bool = True
    device: str = "cpu"  # where the frozen encoder runs


_DP_POLICIES: dict[int, tuple] = {}


def run_dp_one(spec: DPRolloutSpec, episode_seed: int) -> dict[str, Any]:
    """Roll out one episode of ``spec`` (in a worker or in-process; one torch thread either way)."""
    env, ren = cached_env(spec.task, spec.camera, spec.size, spec.fast_render, spec.encoder is not None)
    encoder = None if spec.encoder is None else cached_encoder(spec.encoder, spec.device, spec.size)
    key = id(spec.policy)
    if key not in _DP_POLICIES or _DP_POLICIES[key][0] is not spec.policy:
        _DP_POLICIES.clear()
        _DP_POLICIES[key] = (spec.policy, policy_from_state(spec.policy))
    policy = _DP_POLICIES[key][1]
    return rollout_dp_episode(policy, env, ren, encoder, episode_seed, spec.horizon, spec.proprio,
                              spec.stop_on_success)


def _dp_job(job: tuple[DPRolloutSpec, int]) -> dict[str, Any]:
    return run_dp_one(*job)


def run_dp_episodes(spec: DPRolloutSpec, seeds: Sequence[int], pool=None, progress: bool = False,
                    desc: str = "dp rollouts") -> list[dict[str, Any]]:
    """Roll ``spec`` out from each episode seed (over ``pool``'s workers when given); results in seed order."""
    return map_episodes(_dp_job, spec, seeds, pool, progress, desc)


def close_dp_cached() -> None:
    """Close the envs/renderers cached in this process (shared with the VC-1 rollouts) and drop the policies."""
    close_cached()
    _DP_POLICIES.clear()


__all__ = ["rollout_dp_episode", "DPRolloutSpec", "run_dp_one", "run_dp_episodes", "close_dp_cached"]
