"""A demo expert that plans: a shipped actor plus a shooting search in the simulator itself.

At each step the expert tries ``candidates`` first actions — the actor's own, then the actor's plus Gaussian
noise of σ ``sigma`` on the normalised action, drawn from the episode's seed — rolls each one out for
``horizon`` steps with the actor, and executes the first action of the best. "Best" is the highest summed
reward, except that a candidate whose episode ends early (pen: a drop) ranks below every one that does not;
ties keep the earlier candidate, so the actor's own action wins any tie. The simulator is snapshotted before
the search and restored exactly after each candidate (MuJoCo's full integration state, ``mj_getState``), so
the executed episode is a pure function of its seed, and with ``candidates = 1`` it is the actor's episode
bit for bit.

Why: an actor trained by RL on this CPU plateaus below the level its benchmark's demos were made at (Adroit
pen: SAC's final checkpoint meets the success rule on 56 % of the card's starts; CortexBench's demos came from
DAPG experts). Planning with the true simulator is a privileged expert, as DAgger's or a scripted expert is:
only its demonstrations reach the encoders, labelled with the action it executed; the behaviour-cloned policy
never plans. The card records the actor alone and the planner on the same starts (``experts lookahead``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spa_lite.utils.validate import check_range


@dataclass(frozen=True)
class Lookahead:
    """A lookahead expert's settings (part of its expert id, so demos of other settings never mix)."""

    candidates: int = 8  # first actions tried at each step, the actor's own first
    horizon: int = 15  # steps each candidate is rolled out (its first action, then the actor's)
    sigma: float = 0.1  # Gaussian σ on the normalised action around the actor's, for candidates 1 ..

    def __post_init__(self) -> None:
        check_range("candidates", self.candidates, 1, 256, integer=True)
        check_range("horizon", self.horizon, 1, 1000, integer=True)
        check_range("sigma", self.sigma, 0.0, 2.0)


def mujoco_snapshot(model, data) -> np.ndarray:
    """The full integration state of a MuJoCo ``data`` (qpos, qvel, act, warm start, time, mocap, ...)."""
    import mujoco

    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    out = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, out, spec)
    return out


def mujoco_restore(model, data, state: np.ndarray) -> None:
    """Set ``data`` back to a :func:`mujoco_snapshot` and recompute what derives from it (``mj_forward``, for the
    renderer and the env's own checks). ``mj_forward`` rewrites the solver's warm start, which the next step
    starts from, so the state is set once more after it: the next steps are then bit for bit the ones that
    would have followed the snapshot."""
    import mujoco

    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    mujoco.mj_setState(model, data, state, spec)
    mujoco.mj_forward(model, data)
    mujoco.mj_setState(model, data, state, spec)


class LookaheadExpert:
    """``actor`` (state → normalised action) plus the shooting search of :class:`Lookahead` in ``env``.

    ``env`` provides ``state()``, ``step(action)`` → (state, reward, done, info), ``horizon``, ``t``, and
    ``snapshot()`` / ``restore(snap)`` (its simulator and its own counters). ``reset(episode_seed)`` seeds the
    candidates' noise; ``expert()`` → the action to execute in the env's current state. ``searches`` counts
    the steps at which a candidate other than the actor's own won."""

    def __init__(self, env, actor, settings: Lookahead = Lookahead(), low: float = -1.0, high: float = 1.0) -> None:
        for name in ("snapshot", "restore", "step", "state"):
            if not callable(getattr(env, name, None)):
                raise TypeError(f"env={type(env).__name__} has no {name}(): a lookahead expert needs a simulator "
                                f"it can snapshot and restore")
        self.env, self.actor, self.s = env, actor, settings
        self.low, self.high = low, high
        self.rng = np.random.default_rng(0)
        self.steps = self.overrides = 0

    def reset(self, episode_seed: int = 0) -> None:
        self.rng = np.random.default_rng([int(episode_seed), 0x100C])
        self.steps = self.overrides = 0

    def _score(self, first) -> tuple[bool, float]:
        env = self.env
        s, r, done, _ = env.step(first)
        total = r
        for _ in range(self.s.horizon - 1):
            if done:
                break
            s, r, done, _ = env.step(self.actor(s))
            total += r
        ended_early = done and env.t < env.horizon
        return (not ended_early, float(total))

    def act(self, obs) -> np.ndarray:
        mu = np.asarray(self.actor(obs), dtype=np.float32)
        self.steps += 1
        if self.s.candidates == 1:
            return mu
        noise = self.rng.standard_normal((self.s.candidates - 1, mu.size)).astype(np.float32) * self.s.sigma
        cands = [mu] + [np.clip(mu + n.reshape(mu.shape), self.low, self.high) for n in noise]
        snap = self.env.snapshot()
        best, best_i = None, 0
        for i, a in enumerate(cands):
            self.env.restore(snap)
            score = self._score(a)
            if best is None or score > best:
                best, best_i = score, i
        self.env.restore(snap)
        self.overrides += best_i != 0
        return cands[best_i]

    def __call__(self) -> np.ndarray:
        return self.act(self.env.state())


__all__ = ["Lookahead", "LookaheadExpert", "mujoco_snapshot", "mujoco_restore"]
