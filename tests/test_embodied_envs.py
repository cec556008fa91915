"""Meta-World envs, cameras and demonstrations: determinism, orientation, experts, bad input."""
import os
import subprocess
import sys

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from spa_lite.embodied.demos import DemoConfig, expert_policy, load_demos, run_expert_episode  # noqa: E402
from spa_lite.embodied.envs import (CAMERAS, FLIPPED_CAMERAS, PixelRenderer, check_gl, make_env,  # noqa: E402
                                    project, reset_env)
from spa_lite.embodied.tasks import VC1_METAWORLD_TASKS, parse_tasks, resolve_task  # noqa: E402

FIXED = [c for c in CAMERAS if c not in ("behindGripper", "gripperPOV")]  # gripper cameras move with the hand


@pytest.fixture(scope="module")
def env():
    e = make_env("button-press-topdown", seed=0)
    reset_env(e, 3)
    yield e
    e.close()


@pytest.mark.parametrize("task", VC1_METAWORLD_TASKS)
def test_scripted_expert_succeeds_on_the_paper_five(task):
    env = make_env(task)
    ep = run_expert_episode(env, expert_policy(task), episode_seed=1_000_000, horizon=250)
    env.close()
    assert ep["success"][-1], f"{task}: expert not successful at the last of 250 steps"
    assert ep["actions"].shape == (250, 4) and np.abs(ep["actions"]).max() <= 1.0  # clipped to the action box
    np.testing.assert_array_equal(ep["proprio"], ep["obs"][:, :4])


def test_same_seed_same_episode_different_seed_different_start(env):
    ex = expert_policy("button-press-topdown")
    a = run_expert_episode(env, ex, 123, 40)
    b = run_expert_episode(env, ex, 123, 40)
    np.testing.assert_array_equal(a["obs"], b["obs"])  # bit-identical
    np.testing.assert_array_equal(a["actions"], b["actions"])
    starts = np.stack([reset_env(env, s) for s in (100, 101, 200, 300)])
    obj = starts[:, 4:7]  # object position: re-drawn per episode seed (VC-1: _freeze_rand_vec=False)
    assert len({tuple(np.round(o, 6)) for o in obj}) == 4
    np.testing.assert_array_equal(starts[0], reset_env(env, 100))


def test_frames_are_rendered_at_the_requested_size_and_deterministic(env):
    r = PixelRenderer(env, 64, "top_cap2")
    reset_env(env, 5)
    f1 = r.render(env.data)
    reset_env(env, 5)
    f2 = r.render(env.data)
    reset_env(env, 6)
    f3 = r.render(env.data)
    r.close()
    assert f1.shape == (64, 64, 3) and f1.dtype == np.uint8
    np.testing.assert_array_equal(f1, f2)
    assert not np.array_equal(f1, f3)  # the button box moved


def _table_heights(env, r, flip):
    """World z of every table-top pixel, back-projected with the render's depth and the
    camera model, reading pixels as flipped (``flip``) or not."""
    m = env.model
    top = [g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body("tablelink").id][0]  # the table-top box
    s = r.size
    seg, depth = r.render(env.data, "segmentation"), r.render(env.data, "depth")
    K, R, pos = r.camera_pose(env.data)
    vs, us = np.nonzero(seg == top)
    uu, vv = (s - 1 - us, s - 1 - vs) if flip else (us, vs)
    rays = np.stack([uu + 0.5, vv + 0.5, np.ones_like(uu)], 1) @ np.linalg.inv(K).T  # [N, 3], z = 1
    return (rays * depth[vs, us][:, None]) @ R.T + pos  # [N, 3] world points


@pytest.mark.parametrize("camera", CAMERAS)
def test_rendered_pixels_agree_with_camera_geometry_and_are_upright(env, camera):
    """The table top (z = 0) back-projects onto z = 0 from every camera when frames are read
    with our flips, and not when the flip is inverted (the corner cameras render upside
    down); world-up points up the image."""
    reset_env(env, 3)
    r = PixelRenderer(env, 64, camera)
    w = _table_heights(env, r, r.flip)
    assert len(w) > 40
    assert abs(w[:, 2].mean()) < 0.01 and w[:, 2].std() < 0.02, (w[:, 2].mean(), w[:, 2].std())
    if camera not in ("topview", "gripperPOV"):  # looking straight down at a flat table: flip-blind
        assert _table_heights(env, r, not r.flip)[:, 2].std() > 0.04
    if camera in FIXED and camera != "topview":
        K, R, pos = r.camera_pose(env.data)
        hand = env.data.body("hand").xpos
        up = project(K, R, pos, np.stack([hand, hand + [0, 0, 0.05]]))
        dv = (up[1, 1] - up[0, 1]) * (-1 if r.flip else 1)
        assert dv < -1.0, f"{camera}: world-up points down the image (dv={dv:.2f})"
    assert (camera in FLIPPED_CAMERAS) == r.flip
    r.close()


def test_corner_camera_frames_are_rotated_180_degrees(env):
    r = PixelRenderer(env, 32, "corner")
    r.flip = False
    raw = r.render(env.data)
    r.flip = True
    np.testing.assert_array_equal(r.render(env.data), raw[::-1, ::-1])
    r.close()


def test_demos_are_cached_resumable_and_extendable(tmp_path):
    cfg = DemoConfig(task="drawer-open", n_demos=1, size=32, horizon=150)
    d1 = load_demos(cfg, root=tmp_path, progress=False)
    folder = tmp_path / cfg.cache_key()
    f = next(folder.glob("ep_*.npz"))
    mtime = f.stat().st_mtime_ns
    d2 = load_demos(DemoConfig(task="drawer-open-v3", n_demos=2, size=32, horizon=150), root=tmp_path, progress=False)
    assert f.stat().st_mtime_ns == mtime  # reused, not re-collected
    assert len(d2) == 2 and d2[0]["episode_seed"] == d1[0]["episode_seed"]
    np.testing.assert_array_equal(d2[0]["frames"], d1[0]["frames"])
    assert d1[0]["frames"].shape == (150, 32, 32, 3) and d1[0]["success"][-1]
    assert d2[0]["episode_seed"] != d2[1]["episode_seed"]


def test_bad_input_names_the_parameter():
    with pytest.raises(ValueError, match="task='drawer-opn'"):
        resolve_task("drawer-opn")
    with pytest.raises(ValueError, match="tasks="):
        parse_tasks("")
    assert parse_tasks("vc1,reach-v3") == list(VC1_METAWORLD_TASKS) + ["reach"]
    with pytest.raises(ValueError, match="n_demos=0"):
        DemoConfig(n_demos=0)
    with pytest.raises(ValueError, match="camera='side'"):
        DemoConfig(camera="side")
    with pytest.raises(ValueError, match="horizon=501"):
        DemoConfig(horizon=501)


@pytest.mark.parametrize("value", ["disable", ""])
def test_no_gl_fails_with_a_clear_message(value):
    env = {**os.environ, "MUJOCO_GL": value}
    code = "from spa_lite.embodied.envs import check_gl\ntry:\n    check_gl()\nexcept ValueError as e:\n    print(e)\n"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert f"MUJOCO_GL={value!r}" in out.stdout and "egl" in out.stdout, out.stdout + out.stderr


def test_check_gl_passes_here():
    assert check_gl() == os.environ["MUJOCO_GL"].lower()
