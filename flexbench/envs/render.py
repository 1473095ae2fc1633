"""Frames of the environment's arm: an offscreen RGB image (``rgb_array``) or MuJoCo's viewer (``human``).

The offscreen frame is drawn with MuJoCo's own renderer functions (``mjv_updateScene``, ``mjr_render``,
``mjr_readPixels``) in an OpenGL context of the backend that ``MUJOCO_GL`` names (``egl``, ``osmesa``,
``glfw``); when ``MUJOCO_GL`` is unset, ``glfw`` where a display exists and ``egl`` (headless) where none
does. ``mujoco.Renderer`` is not used because it fixes its backend when mujoco is imported, so that a
headless process that imported mujoco without ``MUJOCO_GL`` (any flexbench process) could not render.
The camera looks along the joints' axis (y) at the base, from far enough to see the whole arm in every
pose; the reference pose ``theta_d`` is drawn as a translucent ghost of the arm.
"""

from __future__ import annotations

import os
import sys

import mujoco
import numpy as np

from ..errors import ParameterError

__all__ = ["FrameRenderer", "HumanViewer", "has_display", "gl_backend"]

#: RGBA of the reference ghost (light grey, translucent).
GHOST_RGBA = (0.85, 0.85, 0.85, 0.35)
#: The headless packages named in the error when no offscreen context can be made (Debian).
_PACKAGES = {"egl": "libegl1 libegl-mesa0 libgl1-mesa-dri", "osmesa": "libosmesa6", "glfw": "a display"}


def has_display() -> bool:
    """Whether a window can be opened (X11 or Wayland on Linux; always elsewhere)."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def gl_backend() -> str:
    """The OpenGL backend for offscreen frames: ``MUJOCO_GL``, else ``glfw`` with a display, ``egl`` without."""
    name = os.environ.get("MUJOCO_GL", "").lower().strip()
    if name in ("", "enable", "enabled", "on", "true", "1"):
        return "glfw" if has_display() else "egl"
    if name not in ("egl", "osmesa", "glfw"):
        raise ParameterError(f"MUJOCO_GL = {name!r}: render_mode='rgb_array' draws with egl, osmesa or glfw")
    return name


def _context(backend: str, width: int, height: int):
    try:
        if backend == "egl":
            from mujoco.egl import GLContext
        elif backend == "osmesa":
            from mujoco.osmesa import GLContext
        else:
            from mujoco.glfw import GLContext
        ctx = GLContext(width, height)
        ctx.make_current()
        return ctx
    except Exception as exc:  # noqa: BLE001  (any backend failure is one line naming the fix)
        msg = " ".join(str(exc).split()) or type(exc).__name__
        raise ParameterError(f"render_mode='rgb_array': no OpenGL context with MUJOCO_GL={backend} ({msg}); "
                             f"install {_PACKAGES[backend]}, or set MUJOCO_GL to egl or osmesa before Python "
                             "starts") from None


class FrameRenderer:
    """Offscreen RGB frames of a model's data.

    Parameters
    ----------
    model : mujoco.MjModel
    width, height : int
        Frame size (pixels), at most the model's offscreen buffer (``visual/global offwidth``, 640 x 480
        by default).
    ghost_qpos : callable, optional
        ``ghost_qpos(qpos)`` writes the reference pose into a copy of ``qpos`` (drawn translucent).
    """

    def __init__(self, model: mujoco.MjModel, width: int = 480, height: int = 480, ghost_qpos=None) -> None:
        self.check_size(model, width, height)
        self.model, self.width, self.height = model, width, height
        self._ctx = _context(gl_backend(), width, height)
        self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._scene = mujoco.MjvScene(model, maxgeom=2 * model.ngeom + 100)
        self._opt = mujoco.MjvOption()
        self._pert = mujoco.MjvPerturb()
        self._data, self._ghost_data = mujoco.MjData(model), mujoco.MjData(model)
        self._ghost = ghost_qpos
        self.camera = self._camera(model)
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.empty((height, width, 3), dtype=np.uint8)

    @staticmethod
    def check_size(model: mujoco.MjModel, width: int, height: int) -> None:
        """Refuse (ParameterError) a frame size outside 1..the model's offscreen buffer."""
        for key, v, top in (("width", width, model.vis.global_.offwidth),
                            ("height", height, model.vis.global_.offheight)):
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= top:
                raise ParameterError(f"{key} = {v!r}: must be a whole number of pixels in 1..{top} (the model's "
                                     "offscreen buffer)")

    @staticmethod
    def _camera(model: mujoco.MjModel) -> mujoco.MjvCamera:
        # The arm's reach: the geoms' farthest point from the base in the model's reference pose.
        d = mujoco.MjData(model)
        mujoco.mj_kinematics(model, d)
        reach = float(np.max(np.linalg.norm(d.geom_xpos, axis=1) + model.geom_rbound)) if model.ngeom else 1.0
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = 0.0
        cam.azimuth, cam.elevation = 90.0, 0.0          # along +y: the planar arms swing in the x-z plane
        cam.distance = 1.1 * reach / np.tan(np.radians(model.vis.global_.fovy) / 2)
        return cam

    def render(self, qpos: np.ndarray) -> np.ndarray:
        """The frame of the pose ``qpos`` (nq,), shape (height, width, 3), uint8 (a new array).

        The pose is copied into the renderer's own ``MjData`` (the plant's ``MjData`` is read, never
        written, and its positions lag ``qpos`` by the last physics step's forward pass)."""
        self._ctx.make_current()
        m, scn, d = self.model, self._scene, self._data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        mujoco.mjv_updateScene(m, d, self._opt, self._pert, self.camera, mujoco.mjtCatBit.mjCAT_ALL, scn)
        if self._ghost is not None:
            g = self._ghost_data
            g.qpos[:] = qpos
            self._ghost(g.qpos)
            mujoco.mj_kinematics(m, g)
            first = scn.ngeom
            mujoco.mjv_addGeoms(m, g, self._opt, self._pert, int(mujoco.mjtCatBit.mjCAT_DYNAMIC), scn)
            for i in range(first, scn.ngeom):
                scn.geoms[i].rgba[:] = GHOST_RGBA
        mujoco.mjr_render(self._rect, scn, self._con)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._con)
        return np.flipud(self._rgb).copy()            # OpenGL's rows start at the bottom

    def close(self) -> None:
        if self._ctx is not None:
            self._con.free()
            self._ctx.free()
            self._ctx = None


class HumanViewer:
    """MuJoCo's passive viewer window on a model's data (needs a display)."""

    def __init__(self) -> None:
        if not has_display():
            raise ParameterError("render_mode='human' needs a display (DISPLAY and WAYLAND_DISPLAY are unset); "
                                 "use render_mode='rgb_array' for frames without one")
        self._handle = None

    def render(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        if self._handle is None:
            import mujoco.viewer

            self._handle = mujoco.viewer.launch_passive(model, data, show_left_ui=False, show_right_ui=False)
        if self._handle.is_running():
            self._handle.sync()

    def close(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None
