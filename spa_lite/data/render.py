"""MuJoCo offscreen rendering of RGB, metric z-depth and semantic class maps.

One :class:`ViewRenderer` per scene: it owns a MuJoCo render context on a GL context
shared by the process (freed at exit, which avoids EGL tracebacks) and renders any
number of frames by writing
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
    """No anti-aliasing (must be set before the model's render context is made)."""
    model.vis.quality.offsamples = 0


_SHARED_GL = None


def _shared_gl_context():
    """One GL context per process, made current (a fresh one costs ~0.2 s on llvmpipe).

    Freed at interpreter exit, before EGL itself is torn down (no tracebacks at exit).
    """
    global _SHARED_GL
    if _SHARED_GL is None:
        import atexit

        from mujoco import gl_context

        _SHARED_GL = gl_context.GLContext(64, 64)  # rendering goes to MuJoCo's own offscreen buffer

        def _free():
            global _SHARED_GL
            if _SHARED_GL is not None:
                _SHARED_GL.free()
                _SHARED_GL = None

        atexit.register(_free)
    _SHARED_GL.make_current()
    return _SHARED_GL


class ViewRenderer:
    """Renders (rgb uint8 [H,W,3], depth float32 [H,W], semantic int64 [H,W]) for OpenCV poses.

    ``geom_class`` [ngeom] maps a geom id to its class id. ``camera`` names the fixed
    camera whose pose is overwritten (the procedural scenes' ``"view"``; any
    world-attached camera of a simulator's model).

    Built on MuJoCo's public rendering API (``MjvScene``, ``MjrContext``, ``mjr_render``,
    ``mjr_readPixels``) like ``mujoco.Renderer``, with two differences that make it
    ~3x faster per scene: the GL context is shared by all scenes of a process, and one
    segmentation pass yields both the class map and the depth buffer (2 passes a view).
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
        if size > model.vis.global_.offwidth or size > model.vis.global_.offheight:
            model.vis.global_.offwidth = model.vis.global_.offheight = size
        self.lut = np.asarray(geom_class, dtype=np.int64)  # [ngeom] geom id → class id
        self.size = size
        _shared_gl_context()
        self.scene = mujoco.MjvScene(model, maxgeom=10000)
        self.option = mujoco.MjvOption()
        self.ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self.ctx)
        self.ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR  # as mujoco.Renderer reads it
        self.rect = mujoco.MjrRect(0, 0, size, size)
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.cam.fixedcamid = self.cam_id
        flags = self.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0
        extent = model.stat.extent
        self.near, self.far = model.vis.map.znear * extent, model.vis.map.zfar * extent

    def _set_pose(self, cam2world: np.ndarray) -> None:
        from spa_lite.data.cameras import CV_TO_MUJOCO

        self.data.cam_xpos[self.cam_id] = cam2world[:3, 3]
        self.data.cam_xmat[self.cam_id] = (cam2world[:3, :3] @ CV_TO_MUJOCO).reshape(-1)

    def _linear_depth(self, buf: np.ndarray) -> np.ndarray:
        """OpenGL depth buffer [0, 1] → z-depth in metres (the perspective projection inverted)."""
        n, f = np.float32(self.near), np.float32(self.far)
        c = np.float32(-0.5) * (-(f + n) / (f - n)) - np.float32(0.5)
        d = np.float32(-0.5) * (-(np.float32(2) * f * n) / (f - n))
        return (d / (buf.astype(np.float64) + c)).astype(np.float32)

    def render(self, cam2world: np.ndarray):
        """Render one view from an OpenCV cam2world [4, 4]."""
        if self.ctx is None:
            raise RuntimeError("ViewRenderer.render called after close")
        mj, S = self._mj, self.size
        _shared_gl_context()
        self._set_pose(cam2world)
        mj.mjv_updateScene(self.model, self.data, self.option, None, self.cam,
                           mj.mjtCatBit.mjCAT_ALL.value, self.scene)
        rgb = np.empty((S, S, 3), np.uint8)
        mj.mjr_render(self.rect, self.scene, self.ctx)
        mj.mjr_readPixels(rgb, None, self.rect, self.ctx)
        # segmentation pass: geoms drawn in id colours; its depth buffer is the same geometry
        flags = self.scene.flags
        flags[mj.mjtRndFlag.mjRND_SEGMENT] = 1
        flags[mj.mjtRndFlag.mjRND_IDCOLOR] = 1
        ids, buf = np.empty((S, S, 3), np.uint8), np.empty((S, S), np.float32)
        mj.mjr_render(self.rect, self.scene, self.ctx)
        mj.mjr_readPixels(ids, buf, self.rect, self.ctx)
        flags[mj.mjtRndFlag.mjRND_SEGMENT] = 0
        flags[mj.mjtRndFlag.mjRND_IDCOLOR] = 0
        ids = ids.astype(np.int64)
        segid = ids[..., 0] + ids[..., 1] * 256 + ids[..., 2] * 65536  # 0 = nothing, else segid + 1
        seg2class = np.zeros(self.scene.ngeom + 1, np.int64)
        seg2geom = np.zeros(self.scene.ngeom + 1, bool)
        for g in self.scene.geoms[: self.scene.ngeom]:
            if g.segid >= 0 and g.objtype == mj.mjtObj.mjOBJ_GEOM:
                seg2class[g.segid + 1] = self.lut[g.objid]
                seg2geom[g.segid + 1] = True
        segid = np.clip(segid, 0, self.scene.ngeom)
        semantic = seg2class[segid]  # [H, W]
        depth = self._linear_depth(buf)
        depth[~seg2geom[segid]] = 0.0  # nothing (or a non-geom decoration) was hit
        # OpenGL rows run bottom-up: flip to image rows (row 0 = top)
        return rgb[::-1].copy(), depth[::-1].copy(), semantic[::-1].copy()

    def close(self) -> None:
        if self.ctx is not None:
            _shared_gl_context()
            self.ctx.free()
            self.ctx = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


_CACHED: dict[tuple[int, int, int], ViewRenderer] = {}


def cached_renderer(model, data, geom_class, size: int, fovy: float, camera: str | int = "view") -> ViewRenderer:
    """A :class:`ViewRenderer` kept for a model that outlives its scene (a cached simulator
    env): making its render context uploads every mesh and texture (~0.3 s for Meta-World).
    Freed by :func:`release_cached` (the build does it at its end)."""
    key = (id(model), id(data), size)
    r = _CACHED.get(key)
    if r is None or r.model is not model or r.data is not data:
        r = _CACHED[key] = ViewRenderer(model, data, geom_class, size, fovy, camera)
    else:
        r.lut = np.asarray(geom_class, dtype=np.int64)
        model.cam_fovy[r.cam_id] = fovy
    return r


def release_cached() -> None:
    while _CACHED:
        _CACHED.popitem()[1].close()
