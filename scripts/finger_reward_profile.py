"""Where the shipped finger-spin expert loses reward (issue 30): per evaluation start, the first rewarded policy step,
the mean reward per step after it (2 at most: action repeat 2) and the steps at zero after it.

    MUJOCO_GL=egl .venv/bin/python scripts/finger_reward_profile.py [--starts 3] [--experts data/experts]
"""
from __future__ import annotations

import argparse

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--starts", type=int, default=3, help="evaluation starts EVAL_SEED_BASE + k, k < STARTS (>= 1)")
    ap.add_argument("--experts", default="data/experts", help="the experts folder holding dmc/finger-spin")
    a = ap.parse_args(argv)
    if a.starts < 1:
        ap.error(f"--starts={a.starts}: allowed: an integer >= 1")
    from spa_lite.embodied.dmc import DMCEnv
    from spa_lite.embodied.experts import EVAL_SEED_BASE, load_expert

    actor = load_expert("dmc", "finger-spin", a.experts)
    for k in range(a.starts):
        env = DMCEnv("finger-spin")
        s, rs, done = env.reset(EVAL_SEED_BASE + k), [], False
        while not done:
            s, r, done, _ = env.step(actor(s))
            rs.append(r)
        env.close()
        rs = np.asarray(rs)
        first = int(np.argmax(rs > 0)) if (rs > 0).any() else -1
        after = rs[first:] if first >= 0 else rs
        print(f"start {EVAL_SEED_BASE + k}: return {rs.sum():.0f}, first reward at step {first}, mean reward per step "
              f"after it {after.mean():.3f} (of 2), steps at zero after it {int((after == 0).sum())} of {len(after)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
