"""Offscreen colour + depth rendering of fixed MuJoCo cameras, with OpenCV-convention intrinsics and extrinsics.

One :class:`CameraRenderer` owns one OpenGL context (EGL on a headless machine: ``MUJOCO_GL=egl``, set by
``import sdp``) and renders colour and depth of a camera in a single pass (``mjr_render`` + one ``mjr_readPixels``).
Shadows, reflections, skybox, fog and haze are off and multi-sampling is off in the model (``offsamples = 0``). Call
:meth:`CameraRenderer.close` (or use it as a context manager): EGL complains at interpreter exit about contexts left
open.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np

from sdp.geometry.pointcloud import intrinsics_from_fovy

__all__ = ["CameraRenderer", "camera_intrinsics", "camera_to_world"]

# MuJoCo camera frame (x right, y up, looking along -z) -> OpenCV camera frame (x right, y down, looking along +z)
_GL_TO_CV = np.diag([1.0, -1.0, -1.0])


def _gl_context(width: int, height: int):
    """An offscreen OpenGL context of the backend named by ``MUJOCO_GL`` now (``egl`` unless set).

    ``mujoco.GLContext`` is fixed when MuJoCo is first imported; a program that imported MuJoCo before ``sdp`` set
    ``MUJOCO_GL=egl`` would otherwise get GLFW, which fails without a display.
    """
    backend = os.environ.get("MUJOCO_GL", "egl").lower()
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        GLContext = mujoco.GLContext
    return GLContext(width, height)


def camera_intrinsics(model: mujoco.MjModel, cam_id: int, width: int, height: int) -> np.ndarray:
    """Intrinsics ``K (3, 3)`` in pixels of camera ``cam_id`` rendered at ``width x height`` (square pixels)."""
    return intrinsics_from_fovy(float(model.cam_fovy[cam_id]), width, height)


def camera_to_world(data: mujoco.MjData, cam_id: int) -> np.ndarray:
    """Pose ``(4, 4)`` of camera ``cam_id`` in the world, OpenCV camera convention (z along the optical axis, y
    down)."""
    T = np.eye(4)
    T[:3, :3] = data.cam_xmat[cam_id].reshape(3, 3) @ _GL_TO_CV
    T[:3, 3] = data.cam_xpos[cam_id]
    return T


class CameraRenderer:
    """Renders ``(rgb, depth)`` of fixed cameras of one model at ``width x height``.

    ``rgb``: ``(H, W, 3)`` uint8; ``depth``: ``(H, W)`` float32 metres along the optical axis, ``inf`` where nothing was
    hit (beyond the far plane). Row 0 is the top of the image. ``skybox`` draws the sky (for pictures, not for depth).
    ``geom_groups``: the geom groups drawn (default: MuJoCo's, groups 0-2); ``sites``: draw the sites of the groups
    MuJoCo shows by default (off for models whose sites are markers, such as robosuite's).
    """

    def __init__(self, model: mujoco.MjModel, width: int = 320, height: int = 240, skybox: bool = False,
                 geom_groups=None, sites: bool = True):
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise ValueError(f"{width}x{height} exceeds the model's offscreen buffer "
                             f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}")
        self.model, self.width, self.height = model, int(width), int(height)
        self._gl = _gl_context(self.width, self.height)
        self._gl.make_current()
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(model, maxgeom=2000)
        for flag in ("mjRND_SHADOW", "mjRND_REFLECTION", "mjRND_SKYBOX", "mjRND_FOG", "mjRND_HAZE"):
            self._scene.flags[getattr(mujoco.mjtRndFlag, flag)] = 0
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = int(skybox)  # pictures only; depth is never taken then
        self._option = mujoco.MjvOption()
        if geom_groups is not None:
            self._option.geomgroup[:] = [int(g in set(geom_groups)) for g in range(len(self._option.geomgroup))]
        if not sites:
            self._option.sitegroup[:] = 0
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        extent = model.stat.extent
        self.near = float(model.vis.map.znear * extent)
        self.far = float(model.vis.map.zfar * extent)
        self._rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        self._depth = np.empty((self.height, self.width), dtype=np.float32)

    def camera_id(self, name: str) -> int:
        cid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if cid < 0:
            raise ValueError(f"no camera named {name!r}")
        return cid

    def intrinsics(self, cam_id: int) -> np.ndarray:
        """``K (3, 3)`` of camera ``cam_id`` at this renderer's resolution."""
        return camera_intrinsics(self.model, cam_id, self.width, self.height)

    def render(self, data: mujoco.MjData, cam_id: int, depth: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Colour ``(H, W, 3)`` uint8 and (when ``depth``) metric depth ``(H, W)`` float32 of camera ``cam_id``.

        The returned arrays are new copies (safe to keep).
        """
        if self._ctx is None:
            raise RuntimeError("render called after close()")
        self._gl.make_current()
        self._camera.fixedcamid = cam_id
        mujoco.mjv_updateScene(self.model, data, self._option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL,
                               self._scene)
        mujoco.mjr_render(self._rect, self._scene, self._ctx)
        mujoco.mjr_readPixels(self._rgb, self._depth if depth else None, self._rect, self._ctx)
        rgb = np.flipud(self._rgb).copy()
        if not depth:
            return rgb, None
        # reversed-z buffer (1 at the near plane, 0 at the far plane) -> distance along the optical axis
        z = np.flipud(self._depth).astype(np.float64)
        n, f = self.near, self.far
        dist = (n * f) / (n + z * (f - n))
        dist[z <= 0.0] = np.inf
        return rgb, dist.astype(np.float32)

    def close(self) -> None:
        """Free the MuJoCo and OpenGL contexts (idempotent)."""
        if self._ctx is not None:
            self._gl.make_current()
            self._ctx.free()
            self._ctx = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown: nothing sensible left to do
            pass
