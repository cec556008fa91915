"""MuJoCo offscreen rendering of RGB, metric z-depth and semantic class maps.

One :class:`ViewRenderer` per scene: it owns a ``mujoco.Renderer`` (closed on exit, which
avoids EGL tracebacks at interpreter exit) and renders any number of frames by writing
the camera pose straight into ``data.cam_xpos`` / ``data.cam_xmat`` of one fixed camera
(no stereo offset: its ``ipd`` is set to 0). The pose is therefore exact — no free-camera
eye averaging is involved (see shared/notes/simulators.md).

Fast settings, for every family: no shadows, no reflections, no skybox, no
anti-aliasing (``offsamples = 0``). Without anti-aliasing the RGB, depth and
segmentation passes agree pixel for pixel at object edges. Depth is MuJoCo's
linearised depth buffer, i.e. z-depth along the optical axis (metres); pixels no geom
covers get depth 0 and class 0 (void).

If ``MUJOCO_GL`` is unset, this module sets it to ``egl`` before importing MuJoCo (the
headless backend that works on a server); :func:`check_gl` verifies a context can be made.
"""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

GL_HELP = ("set MUJOCO_GL=egl and install the Debian packages libegl1 libegl-mesa0 "
           "libgl1-mesa-dri (or MUJOCO_GL=osmesa with PYOPENGL_PLATFORM=osmesa and libosmesa6)")
_GL_OK: dict[str, bool] = {}

_PROBE = """
import mujoco
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom type="sphere" size="1"/></worldbody></mujoco>')
r = mujoco.Renderer(m, 16, 16)
r.update_scene(mujoco.MjData(m))
r.render()
r.close()
"""


def check_gl() -> None:
    """Raise ``RuntimeError`` (naming MUJOCO_GL, its value and the fix) if MuJoCo cannot render.

    The probe runs in a subprocess, so a broken GL backend cannot leave this process in a
    half-initialised state; the answer is cached per ``MUJOCO_GL`` value.
    """
    backend = os.environ.get("MUJOCO_GL", "")
    if _GL_OK.get(backend):
        return
    try:
        out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                             timeout=120, env=dict(os.environ))
        ok, err = out.returncode == 0, out.stderr.strip().splitlines()[-1:] or [""]
    except (OSError, subprocess.TimeoutExpired) as e:  # pragma: no cover
        ok, err = False, [repr(e)]
    if not ok:
        raise RuntimeError(f"MUJOCO_GL={backend!r}: MuJoCo cannot create an OpenGL context "
                           f"({err[0]}); allowed: a working headless backend — {GL_HELP}")
    _GL_OK[backend] = True


def fast_render_settings(model) -> None:
    """No anti-aliasing (set before creating a Renderer); shadows/reflections go per scene."""
    model.vis.quality.offsamples = 0


class ViewRenderer:
    """Renders (rgb uint8 [H,W,3], depth float32 [H,W], semantic int64 [H,W]) for OpenCV poses.

    ``geom_class`` [ngeom] maps a geom id to its class id. ``camera`` names the fixed
    camera whose pose is overwritten (the procedural scenes' ``"view"``; any
    world-attached camera of a simulator's model).
    """

    def __init__(self, model, data, geom_class: np.ndarray, size: int, fovy: float,
                 camera: str | int = "view"):
        import mujoco

        self._mj = mujoco
        self.model, self.data = model, data
        self.cam_id = model.camera(camera).id
        model.cam_fovy[self.cam_id] = fovy
        model.cam_ipd[self.cam_id] = 0.0
        fast_render_settings(model)
        # semantic lookup: index by geom id + 1 so id -1 (nothing) maps to void
        self.lut = np.concatenate([[0], np.asarray(geom_class, dtype=np.int64)])
        self.size = size
        self.renderer = mujoco.Renderer(model, size, size)
        flags = self.renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0

    def _set_pose(self, cam2world: np.ndarray) -> None:
        from spa_lite.data.cameras import CV_TO_MUJOCO

        self.data.cam_xpos[self.cam_id] = cam2world[:3, 3]
        self.data.cam_xmat[self.cam_id] = (cam2world[:3, :3] @ CV_TO_MUJOCO).reshape(-1)

    def render(self, cam2world: np.ndarray):
        """Render one view from an OpenCV cam2world [4, 4]."""
        r, mj = self.renderer, self._mj
        self._set_pose(cam2world)
        r.update_scene(self.data, camera=self.cam_id)
        rgb = r.render().copy()  # [H, W, 3] uint8
        r.enable_depth_rendering()
        r.update_scene(self.data, camera=self.cam_id)
        depth = r.render().astype(np.float32)  # [H, W] z-depth, metres
        r.disable_depth_rendering()
        r.enable_segmentation_rendering()
        r.update_scene(self.data, camera=self.cam_id)
        seg = r.render()  # [H, W, 2] (object id, object type)
        r.disable_segmentation_rendering()
        is_geom = seg[..., 1] == int(mj.mjtObj.mjOBJ_GEOM)
        ids = np.where(is_geom, seg[..., 0], -1)
        semantic = self.lut[ids + 1]  # [H, W]
        depth[~is_geom] = 0.0
        return rgb, depth, semantic

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
