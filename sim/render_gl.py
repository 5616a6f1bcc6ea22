"""A small offscreen MuJoCo renderer that gets RGB, segmentation and depth from two passes, not three.

``mujoco.Renderer`` renders once per output. Depth is best read from the segmentation pass (its flat id
colours are what MuJoCo's own renderer uses for depth too), so one lit pass gives the RGB and one id pass
gives the segmentation and the depth buffer together. The skybox is not drawn: the id pass says which
pixels are empty and they are set to the background colour. Same GL calls, same conventions: images come out
top row first, depth is metres along the viewing axis.
"""

from __future__ import annotations

import mujoco
import numpy as np

_SEGMENT = int(mujoco.mjtRndFlag.mjRND_SEGMENT)
_IDCOLOR = int(mujoco.mjtRndFlag.mjRND_IDCOLOR)
_SKYBOX = int(mujoco.mjtRndFlag.mjRND_SKYBOX)


class OffscreenRenderer:
    """Renders one model's fixed camera at ``size`` x ``size`` pixels; call :meth:`close` when done.

    Pixels that show no geometry get ``background`` (uint8 RGB) exactly.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        size: int,
        camera_id: int,
        option: mujoco.MjvOption,
        background: tuple[int, int, int] = (255, 255, 255),
    ) -> None:
        if mujoco.GLContext is None:
            raise RuntimeError(
                "MuJoCo has no OpenGL backend: set MUJOCO_GL=egl or osmesa before importing it"
            )
        self._model = model
        self._gl = mujoco.GLContext(size, size)
        self._gl.make_current()
        self._ctx: mujoco.MjrContext | None = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(model, maxgeom=max(64, 4 * model.ngeom))
        # Drawing the skybox costs about a third of the frame; empty pixels are filled from the ids instead.
        self._scene.flags[_SKYBOX] = 0
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = camera_id
        self._option = option
        self._rect = mujoco.MjrRect(0, 0, size, size)
        self._rgb = np.empty((size, size, 3), dtype=np.uint8)
        self._ids = np.empty((size, size, 3), dtype=np.uint8)
        self._zbuf = np.empty((size, size), dtype=np.float32)
        self.size = size
        self.background = np.asarray(background, dtype=np.uint8)

    def _metric_depth(self, zbuf: np.ndarray) -> np.ndarray:
        # Undo MuJoCo's reversed-Z perspective projection, as mujoco.Renderer does.
        extent = self._model.stat.extent
        znear = np.float32(self._model.vis.map.znear * extent)
        zfar = np.float32(self._model.vis.map.zfar * extent)
        c = -(zfar + znear) / (zfar - znear)
        d = -(np.float32(2) * zfar * znear) / (zfar - znear)
        c = np.float32(-0.5) * c - np.float32(0.5)
        d = np.float32(-0.5) * d
        return (d / (zbuf.astype(np.float64) + c)).astype(np.float32)

    def render(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Returns rgb (H, W, 3) uint8, geom id (H, W) int32 (-1 where no geom) and depth (H, W) float32 m."""
        if self._ctx is None:
            raise RuntimeError("render called after close")
        self._gl.make_current()
        scene = self._scene
        mujoco.mjv_updateScene(
            self._model, data, self._option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL, scene
        )
        mujoco.mjr_render(self._rect, scene, self._ctx)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._ctx)
        flags = scene.flags.copy()
        try:
            scene.flags[_SEGMENT] = 1
            scene.flags[_IDCOLOR] = 1
            mujoco.mjr_render(self._rect, scene, self._ctx)
            mujoco.mjr_readPixels(self._ids, self._zbuf, self._rect, self._ctx)
        finally:
            np.copyto(scene.flags, flags)
        segid = self._ids.astype(np.int32)
        segid = segid[..., 0] + (segid[..., 1] << 8) + (segid[..., 2] << 16)
        # Segment id 0 is the background; scene geom k (if it is a model geom) draws as k + 1.
        lut = np.full(scene.ngeom + 2, -1, dtype=np.int32)
        for g in scene.geoms[: scene.ngeom]:
            if g.segid >= 0 and g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                lut[g.segid + 1] = g.objid
        geom_id = lut[np.clip(segid, 0, len(lut) - 1)]
        rgb = self._rgb.copy()
        rgb[segid == 0] = self.background
        return (
            np.flipud(rgb).copy(),
            np.flipud(geom_id).copy(),
            np.flipud(self._metric_depth(self._zbuf)).copy(),
        )

    def close(self) -> None:
        if self._ctx is not None:
            self._gl.make_current()
            self._ctx.free()
            self._ctx = None
            self._gl.free()
