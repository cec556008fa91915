"""Meta-World environments and a fast, fixed-camera pixel renderer.

Environments (following the VC-1 protocol, /work/shared/notes/vc1_protocol.md): the
``<task>-v3-goal-observable`` class of metaworld 3.1.1 with object and goal positions
re-drawn at every reset (``_freeze_rand_vec=False``) from the env's own seeded generator
(``seeded_rand_vec=True``), so an episode is a pure function of its seed:
``reset_env(env, seed)`` = ``env.seed(seed); env.reset()``. (``gym.make('Meta-World/MT1')``
instead samples one of 50 goals fixed at construction; the goal-observable class is
the one VC-1 used.) Observations are the 39-D state; ``obs[:4]`` is hand xyz + gripper.

Camera: VC-1 renders Meta-World from ``top_cap2``, a camera that only exists in the
R3M fork (``mode='targetbody' target='tablelink' pos='0 0.9 0.6'``). metaworld 3.1.1 has
no such camera, so ``camera="top_cap2"`` places a MuJoCo *free* camera at that position
looking at the ``tablelink`` body (static, so a fixed pose is the same as targetbody
tracking) with the model's default field of view (45°, as for a model camera). Named
model cameras work too; ``corner``, ``corner2``, ``corner3`` and ``corner4`` render
upside down in metaworld 3.1.1 (measured: the projection of world-up points down the
image; simulators.md lists the first two), so their frames are flipped on both axes
(rotated 180°). ``tests/test_embodied_envs.py`` checks this geometrically for every camera.

Fast rendering (simulators.md): shadows and reflections off and
``model.vis.quality.offsamples = 0`` (set before the Renderer is made) cost 4–10 ms a frame
instead of 80–100 ms; the look changes, so demonstrations and evaluation share it.
"""
from __future__ import annotations

import math
import os
from typing import Literal

import numpy as np

from spa_lite.embodied.tasks import resolve_task
from spa_lite.utils.validate import check_choice, check_range

GL_BACKENDS = ("egl", "osmesa", "glfw", "glx")
NAMED_CAMERAS = ("topview", "corner", "corner2", "corner3", "corner4", "behindGripper", "gripperPOV")
CAMERAS = ("top_cap2",) + NAMED_CAMERAS
FLIPPED_CAMERAS = frozenset({"corner", "corner2", "corner3", "corner4"})  # upside down in metaworld 3.1.1
TOP_CAP2_POS = (0.0, 0.9, 0.6)  # R3M fork: <camera name="top_cap2" mode="targetbody" target="tablelink" .../>
TOP_CAP2_TARGET = "tablelink"
Camera = Literal["top_cap2", "topview", "corner", "corner2", "corner3", "corner4", "behindGripper", "gripperPOV"]


def check_gl() -> str:
    """Check that MuJoCo can render offscreen; returns the backend or raises ValueError.

    ``MUJOCO_GL`` must name a backend (``egl`` on a headless machine); an unset or
    disabled value, or a backend whose libraries are missing, fails here with a message
    instead of deep inside a renderer.
    """
    gl = os.environ.get("MUJOCO_GL", "")
    if gl.lower() not in GL_BACKENDS:
        raise ValueError(f"MUJOCO_GL={gl!r} cannot render pixels; set one of {list(GL_BACKENDS)} "
                         f"(on a headless machine: MUJOCO_GL=egl, packages libegl1 libegl-mesa0 libgl1-mesa-dri)")
    import mujoco

    try:
        ctx = mujoco.GLContext(8, 8)
        ctx.make_current()
        ctx.free()
    except Exception as e:  # missing libraries / no display
        raise ValueError(f"MUJOCO_GL={gl!r}: no OpenGL context could be created ({type(e).__name__}: {e}); "
                         f"install the backend's libraries or choose another of {list(GL_BACKENDS)}") from e
    return gl.lower()


def make_env(task: str, seed: int = 0):
    """A VC-1-style Meta-World env (goal observable, positions re-drawn each reset, seeded)."""
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE

    name = resolve_task(task)
    check_range("seed", seed, 0, integer=True)
    env = ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE[name + "-goal-observable"](seed=seed)
    env._freeze_rand_vec = False  # VC-1: re-randomise object/goal at every reset
    env.seeded_rand_vec = True  # ... from env.np_random, so env.seed(s) fixes the episode
    return env


def reset_env(env, seed: int) -> np.ndarray:
    """Reset to the episode of ``seed`` (metaworld ignores ``reset(seed=...)``); returns obs [39]."""
    env.seed(int(seed))
    obs, _ = env.reset()
    return obs


def free_camera_pose(pos, target) -> tuple[float, float, float]:
    """(distance, azimuth°, elevation°) of a MuJoCo free camera at ``pos`` looking at ``target``.

    MuJoCo places a free camera at ``lookat - distance * f`` with forward
    ``f = (cos el cos az, cos el sin az, sin el)``.
    """
    d = np.asarray(target, float) - np.asarray(pos, float)
    dist = float(np.linalg.norm(d))
    f = d / dist
    return dist, math.degrees(math.atan2(f[1], f[0])), math.degrees(math.asin(f[2]))


class PixelRenderer:
    """Renders an env's current state from one camera as uint8 RGB [H, W, 3] (row 0 = top).

    ``size`` is the square side in px (give the encoder's input size). ``fast`` turns
    off shadows, reflections and multisampling. ``render(data, kind="segmentation")``
    returns geom ids [H, W] (-1 = none) and ``kind="depth"`` metres [H, W], with the same
    flips, for geometric checks.
    """

    def __init__(self, env, size: int = 64, camera: Camera = "top_cap2", fast: bool = True) -> None:
        import mujoco

        check_choice("camera", camera, CAMERAS)
        check_range("size", size, 8, 1024, integer=True)
        check_gl()
        self.model, self.size, self.camera, self.fast = env.model, size, camera, fast
        if fast:
            self.model.vis.quality.offsamples = 0  # before the Renderer: no multisample buffer
        self._r = mujoco.Renderer(self.model, size, size)
        if fast:
            self._r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            self._r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self.flip = camera in FLIPPED_CAMERAS
        if camera == "top_cap2":
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            target = env.data.body(TOP_CAP2_TARGET).xpos.copy()
            cam.lookat[:] = target
            cam.distance, cam.azimuth, cam.elevation = free_camera_pose(TOP_CAP2_POS, target)
            self._cam = cam
        else:
            self._cam = camera

    def render(self, data, kind: Literal["rgb", "segmentation", "depth"] = "rgb") -> np.ndarray:
        check_choice("kind", kind, ("rgb", "segmentation", "depth"))
        if kind == "segmentation":
            self._r.enable_segmentation_rendering()
        elif kind == "depth":
            self._r.enable_depth_rendering()
        self._r.update_scene(data, camera=self._cam)
        img = self._r.render()
        if kind == "segmentation":
            self._r.disable_segmentation_rendering()
            img = img[..., 0]  # [H, W] geom id
        elif kind == "depth":
            self._r.disable_depth_rendering()  # [H, W] metres along the optical axis
        if self.flip:
            img = img[::-1, ::-1]
        return np.ascontiguousarray(img)

    def camera_pose(self, data) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K [3,3], R [3,3] cam→world rotation in OpenCV axes, position [3]) of the *raw* render.

        Frames returned by :meth:`render` are this view flipped on both axes when
        ``self.flip``. OpenCV axes: x right, y down, z forward.
        """
        import mujoco

        h = self.size
        if self.camera == "top_cap2":
            self._r.update_scene(data, camera=self._cam)
            c = mujoco.mjv_averageCamera(self._r.scene.camera[0], self._r.scene.camera[1])
            fwd, up = np.array(c.forward), np.array(c.up)
            R = np.stack([np.cross(fwd, up), -up, fwd], axis=1)
            pos, fovy = np.array(c.pos), float(self.model.vis.global_.fovy)
        else:
            cid = self.model.camera(self.camera).id
            R = data.cam_xmat[cid].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])  # MuJoCo (-z fwd, y up) → OpenCV
            pos, fovy = data.cam_xpos[cid].copy(), float(self.model.cam_fovy[cid])
        f = 0.5 * h / math.tan(math.radians(fovy) / 2)
        K = np.array([[f, 0, h / 2], [0, f, h / 2], [0, 0, 1.0]])
        return K, R, pos

    def close(self) -> None:
        if getattr(self, "_r", None) is not None:
            self._r.close()
            self._r = None

    def __del__(self) -> None:  # avoid EGL tracebacks at exit
        try:
            self.close()
        except Exception:
            pass


def project(K: np.ndarray, R: np.ndarray, pos: np.ndarray, points: np.ndarray) -> np.ndarray:
    """World points [N, 3] → pixel (u, v) [N, 2] of the raw render (pixel centres at +0.5)."""
    pc = (np.asarray(points, float) - pos) @ R  # [N, 3] camera coordinates
    uv = pc @ K.T
    return uv[:, :2] / uv[:, 2:3]


def frames_to_tensor(frames: np.ndarray):
    """uint8 [T, H, W, 3] → float32 torch [T, 3, H, W] in [0, 1] (the encoder's input)."""
    import torch

    x = torch.from_numpy(np.ascontiguousarray(frames))
    return x.permute(0, 3, 1, 2).float().div_(255.0)


def seeded_gym_env(env, seed: int = 0, extra_info=None):
    """A gymnasium ``Env`` for RL experts (stable-baselines3) over one of the kit's suite envs (``reset(seed)`` →
    state; ``step(a)`` → (state, reward, done, info); ``state_dim``, ``action_dim``, ``close()``): float32 state
    observations, ``Box(-1, 1)`` actions, ``truncated`` when ``done``, never ``terminated``. Episode i of the
    adapter is seeded ``seed + i``; ``reset(seed=k)`` restarts the count at k (``_next_seed`` is the count, which
    a resumed training restores). ``extra_info(env)`` → a dict merged into each step's info."""
    import gymnasium as gym

    class SeededGymEnv(gym.Env):
        metadata = {"render_modes": []}

        def __init__(self) -> None:
            self.env = env
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (env.state_dim,), np.float32)
            self.action_space = gym.spaces.Box(-1.0, 1.0, (env.action_dim,), np.float32)
            self._base, self._next_seed = int(seed), 0

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            if seed is not None:  # SB3's vec env passes its own seed (0) at the first reset
                self._next_seed = int(seed)
            obs = self.env.reset(self._base + self._next_seed)
            self._next_seed += 1
            return obs, {}

        def step(self, action):
            obs, r, done, info = self.env.step(action)
            if extra_info is not None:
                info = dict(info, **extra_info(self.env))
            return obs, r, False, bool(done), info

        def close(self) -> None:
            self.env.close()

    return SeededGymEnv()


class FastFrames:
    """Rendering and lifetime shared by the suite envs (DMControl, Adroit, Franka Kitchen): one
    ``mujoco.Renderer`` per square size with the kit's fast look (shadows, reflections and multisampling
    off, as :class:`PixelRenderer`; demonstrations and evaluation share it), closed with the env, which is
    also a context manager. A subclass sets ``self._renderers = {}`` and calls :meth:`_frame` with its model,
    data and camera; :meth:`_close_more` closes anything else it holds."""

    def _fast_renderer(self, model, size: int):
        import mujoco

        if size not in self._renderers:
            check_gl()
            model.vis.quality.offsamples = 0  # before the Renderer: no multisample buffer
            r = mujoco.Renderer(model, size, size)
            r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            self._renderers[size] = r
        return self._renderers[size]

    def _frame(self, model, data, camera, size: int) -> np.ndarray:
        """``camera`` (a name, an id or an ``MjvCamera``) as uint8 [size, size, 3], row 0 = top."""
        check_range("size", size, 8, 1024, integer=True)
        r = self._fast_renderer(model, size)
        r.update_scene(data, camera=camera)
        return np.ascontiguousarray(r.render())

    def _close_more(self) -> None:
        pass

    def close(self) -> None:
        for r in getattr(self, "_renderers", {}).values():
            r.close()
        if hasattr(self, "_renderers"):
            self._renderers.clear()
        self._close_more()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:  # avoid EGL tracebacks at exit
        try:
            self.close()
        except Exception:
            pass


__all__ = ["FastFrames", "CAMERAS", "NAMED_CAMERAS", "FLIPPED_CAMERAS", "TOP_CAP2_POS", "check_gl", "make_env", "reset_env",
           "PixelRenderer", "free_camera_pose", "project", "frames_to_tensor"]
