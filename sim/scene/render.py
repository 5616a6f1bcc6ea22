"""Render a robot inside a scene: one compiled model, re-dressed per sample from a :class:`SceneSpec`.

:class:`SceneRenderer` compiles :func:`sim.scene.mjcf.scene_xml` once and, per frame, writes the spec into
the model's arrays (geom poses, sizes, groups and colours, materials, light parameters, texture pixels, the
camera) before one lit pass (RGB, with shadows) and one segmentation pass (geom id per pixel and depth). The
mask is the robot's *visible* moving parts in that segmentation pass: what a scene object covers is not
robot. :meth:`SceneRenderer.robot_only_mask` renders the moving parts with every scene part hidden, which says
how much of the robot the scene covers.

The camera's vertical field of view spans the sensor's ``height``, so the centred ``height`` x ``height``
square of a ``width`` x ``height`` sensor is the square camera the self-model assumes. Only that square is
drawn: a square viewport with the same vertical field of view gives exactly the pixels of the centre crop
(a pinhole image's columns do not depend on how wide the sensor is), and a quarter of a 640 x 480 frame
is not drawn for nothing. The segmentation pass is drawn at the output resolution (``mask_size``), point
sampled as the white-wall renders are; images come out top row first.
A renderer owns an OpenGL context: create and use it in one process (see ``sim.arm`` for forked workers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from sim.camera import CameraSpec
from sim.scene.mjcf import HIDDEN_GROUP, MESHES, VISIBLE_GROUP, scene_xml, slot_names
from sim.scene.ranges import MAX_BACKDROPS
from sim.scene.spec import Backdrop, SceneFrame, SceneSpec, cross3

_SEGMENT = int(mujoco.mjtRndFlag.mjRND_SEGMENT)
_IDCOLOR = int(mujoco.mjtRndFlag.mjRND_IDCOLOR)
_SKYBOX = int(mujoco.mjtRndFlag.mjRND_SKYBOX)
_SHADOW = int(mujoco.mjtRndFlag.mjRND_SHADOW)


@dataclass
class SceneRender:
    """One frame: rgb (S, S, 3) uint8, the centred square of the sensor; at the mask size M: geom_id (M, M)
    int32 (-1: nothing), depth (M, M) float32 metres along the viewing axis (inf: nothing), robot (M, M)
    bool, the visible moving parts."""

    rgb: np.ndarray
    geom_id: np.ndarray
    depth: np.ndarray
    robot: np.ndarray


def _quat_from_matrix(mat: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(mat, dtype=np.float64).reshape(-1))
    return quat


def _plane_quat(normal: np.ndarray, spin: float) -> np.ndarray:
    z = normal / np.linalg.norm(normal)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = cross3(helper, z)
    x /= np.linalg.norm(x)
    y = cross3(z, x)
    c, s = math.cos(spin), math.sin(spin)
    x, y = c * x + s * y, -s * x + c * y
    return _quat_from_matrix(np.stack([x, y, z], axis=1))


def aim_point(camera: CameraSpec) -> np.ndarray:
    """(3,) the point of the camera's optical axis nearest the base origin (the origin itself for FFKSM's camera):
    where the scene is arranged around."""
    position = np.asarray(camera.position, float)
    return position + camera.forward * max(float(-position @ camera.forward), 0.1)


class SceneRenderer:
    """A robot (MJCF text) in re-dressable scenes, seen by ``camera`` at ``width`` x ``height`` pixels.

    Args:
        robot_xml: the robot's MJCF (e.g. ``sim.robot.robot_xml(options)``).
        camera: the nominal camera (its vertical field of view spans ``height``).
        width, height: sensor size in pixels (640 x 480 by default); ``height`` x ``height`` is drawn.
        mask_size: side of the segmentation pass (the data's resolution).
        textures: the bank backdrops and the table index into: (h, w, 3) uint8 RGB images.
        texture_size: side of each plane's texture in pixels.
        shadow_size: shadow-map side in pixels.
    """

    def __init__(
        self,
        robot_xml: str,
        camera: CameraSpec,
        width: int = 640,
        height: int = 480,
        textures: list[np.ndarray] | None = None,
        texture_size: int = 256,
        shadow_size: int = 512,
        mask_size: int = 100,
    ) -> None:
        if width < 1 or height < 1 or width < height:
            raise ValueError(f"scene render size must be width >= height >= 1, got {width}x{height}")
        if not 1 <= mask_size <= height:
            raise ValueError(f"scene mask size must be in [1, {height}] (the render height), got {mask_size}")
        self.width, self.height, self.camera = int(width), int(height), camera
        self.side, self.mask_size = int(height), int(mask_size)
        self.textures = [np.ascontiguousarray(t, dtype=np.uint8) for t in (textures or [])]
        for k, t in enumerate(self.textures):
            if t.ndim != 3 or t.shape[2] != 3 or min(t.shape[:2]) < 2:
                raise ValueError(f"scene texture {k} must be an (h, w, 3) uint8 image, got shape {t.shape}")
        self.texture_size = int(texture_size)
        self.model = mujoco.MjModel.from_xml_string(
            scene_xml(robot_xml, texture_size, shadow_size, self.side, self.side)
        )
        self.data = mujoco.MjData(self.model)
        self._index_model()
        self._gl = None
        self._ctx: mujoco.MjrContext | None = None

    # -- what is what in the compiled model ---------------------------------------------------------------
    def _index_model(self) -> None:
        m = self.model
        gid = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)  # noqa: E731
        mid = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MATERIAL, name)  # noqa: E731
        self._cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "main")
        self._planes = [gid(f"scene_backdrop_{k}") for k in range(MAX_BACKDROPS)] + [gid("scene_table")]
        self._sky = gid("scene_sky")
        self._plane_tex = [int(m.mat_texid[m.geom_matid[g]].max()) for g in self._planes]
        self._slots = {shape: [gid(n) for n in names] for shape, names in slot_names().items()}
        self._lights = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_LIGHT, f"scene_light_{k}") for k in range(3)]
        self._mat = {n: mid(n) for n in ("scene_arm", "scene_band", "scene_base")}
        names = [m.geom(g).name for g in range(m.ngeom)]
        self.scene_geoms = np.array([n.startswith("scene_") for n in names])
        # Compiled at the identity orientation, the slots would keep following their body's frame: make
        # MuJoCo read geom_pos / geom_quat for them.
        m.geom_sameframe[self.scene_geoms] = 0
        drawn = (m.geom_group < 3) & (m.geom_rgba[:, 3] > 0) & ~self.scene_geoms
        movable = (m.body_weldid != 0)[m.geom_bodyid]
        self.is_movable = movable & ~self.scene_geoms
        self.moving_parts = np.flatnonzero(self.is_movable & drawn)
        self.static_parts = np.flatnonzero(~movable & drawn)
        self._orig = {
            "matid": m.geom_matid.copy(), "rgba": m.geom_rgba.copy(),
            "headlight": (m.vis.headlight.ambient.copy(), m.vis.headlight.diffuse.copy(),
                          m.vis.headlight.specular.copy()),
        }
        self._uploaded: dict[int, tuple] = {}
        self.option = mujoco.MjvOption()
        self.option.geomgroup[:] = [1, 1, 1, 0, 0, 0]
        self.option.sitegroup[:] = 0

    def scene_frame(self, arm_points: np.ndarray, reach: float) -> SceneFrame:
        """The :class:`SceneFrame` a spec is drawn in: the nominal camera, the robot's points at this pose,
        the top of the table (the lowest point of the robot's static parts at rest)."""
        mujoco.mj_forward(self.model, self.data)
        floor = 0.0
        if len(self.static_parts):
            lows = []
            for g in self.static_parts:
                centre, half = self.model.geom_aabb[g, :3], self.model.geom_aabb[g, 3:]
                corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
                world = (corners + centre) @ self.data.geom_xmat[g].reshape(3, 3).T + self.data.geom_xpos[g]
                lows.append(world[:, 2].min())
            floor = float(min(lows))
        c = self.camera
        return SceneFrame(
            camera_pos=np.asarray(c.position, float), look_at=aim_point(c),
            up=-c.rotation_matrix()[:, 1], arm_points=np.asarray(arm_points, float).reshape(-1, 3),
            floor_z=floor, reach=float(reach),
        )

    # -- dressing the model -----------------------------------------------------------------------------
    def _texture(self, plane: int, b: Backdrop) -> None:
        key = (b.texture, b.crop, b.flip, tuple(np.round(b.tint, 4)))
        if self._uploaded.get(plane) == key:
            return
        if not self.textures:
            raise ValueError("the scene has textured planes but the renderer was given no textures")
        img = self.textures[b.texture % len(self.textures)]
        h, w = img.shape[:2]
        side = max(2, int(round(b.crop[2] * min(h, w))))
        top = int(round(b.crop[0] / 0.4 * (h - side) if h > side else 0))
        left = int(round(b.crop[1] / 0.4 * (w - side) if w > side else 0))
        top, left = min(max(top, 0), h - side), min(max(left, 0), w - side)
        t = self.texture_size
        crop = cv2.resize(img[top : top + side, left : left + side], (t, t),
                          interpolation=cv2.INTER_AREA if side > t else cv2.INTER_LINEAR)
        # The tint as a per-channel table: clip(v * tint, 0, 255) truncated, for every byte value v.
        lut = np.clip(np.arange(256, dtype=np.float32)[:, None] * np.asarray(b.tint, np.float32), 0, 255)
        crop = cv2.LUT(crop, lut.astype(np.uint8)[:, None, :])
        # MuJoCo stores 2-D textures bottom row first (and a flipped crop is mirrored left to right).
        crop = cv2.flip(crop, -1 if b.flip else 0)
        tex = self._plane_tex[plane]
        adr = int(self.model.tex_adr[tex])
        self.model.tex_data[adr : adr + t * t * 3] = crop.reshape(-1)
        self._uploaded[plane] = key
        if self._ctx is not None:
            self._make_current()
            mujoco.mjr_uploadTexture(self.model, self._ctx, tex)

    def _plane(self, k: int, b: Backdrop | None) -> None:
        m, g = self.model, self._planes[k]
        if b is None:
            m.geom_group[g] = HIDDEN_GROUP
            return
        m.geom_group[g] = VISIBLE_GROUP
        m.geom_pos[g] = b.centre
        m.geom_quat[g] = _plane_quat(b.normal, b.spin)
        m.geom_size[g] = (b.half_size, b.half_size, max(b.half_size / 4, 0.05))
        self._texture(k, b)

    def apply(self, spec: SceneSpec) -> None:
        """Write ``spec`` into the model (what is off in the spec is restored to the robot file's look)."""
        m = self.model
        for k in range(MAX_BACKDROPS):
            self._plane(k, spec.backdrops[k] if k < len(spec.backdrops) else None)
        self._plane(MAX_BACKDROPS, spec.table)
        for ids in self._slots.values():
            m.geom_group[ids] = HIDDEN_GROUP
        used = {shape: 0 for shape in self._slots}
        for c in spec.clutter:
            k = used[c.shape]
            if k >= len(self._slots[c.shape]):
                continue
            used[c.shape] += 1
            g = self._slots[c.shape][k]
            m.geom_group[g] = VISIBLE_GROUP
            m.geom_pos[g], m.geom_quat[g] = c.pos, c.quat
            if c.shape not in MESHES:
                m.geom_size[g] = c.size
            m.geom_rgba[g] = c.rgba
            mat = m.geom_matid[g]
            m.mat_rgba[mat] = c.rgba
            m.mat_specular[mat], m.mat_shininess[mat] = c.specular, 0.5
        for k, light in enumerate(self._lights):
            on = k < len(spec.lights)
            m.light_active[light] = on
            if not on:
                m.light_castshadow[light] = 0
                continue
            s = spec.lights[k]
            m.light_pos[light], m.light_dir[light] = s.pos, s.dir
            m.light_diffuse[light], m.light_specular[light] = s.rgb, s.rgb * s.specular
            m.light_castshadow[light] = bool(s.castshadow)
        hl = m.vis.headlight
        if spec.ambient is None:
            hl.ambient[:], hl.diffuse[:], hl.specular[:] = self._orig["headlight"]
        else:
            hl.ambient[:] = spec.ambient
            hl.diffuse[:] = 0.1
            hl.specular[:] = 0.0
        m.geom_matid[:] = self._orig["matid"]
        m.geom_rgba[~self.scene_geoms] = self._orig["rgba"][~self.scene_geoms]
        if spec.arm is not None:
            a = spec.arm
            for name, rgba in (("scene_arm", a.rgba), ("scene_band", a.band_rgba), ("scene_base", a.base_rgba)):
                mat = self._mat[name]
                m.mat_rgba[mat] = rgba
                m.mat_specular[mat] = a.specular if name != "scene_base" else 0.1
                m.mat_shininess[mat] = a.shininess
                m.mat_reflectance[mat] = a.reflectance if name != "scene_base" else 0.0
            moving = self.moving_parts
            m.geom_matid[moving] = self._mat["scene_arm"]
            m.geom_rgba[moving] = a.rgba
            if a.mode == "band" and len(moving):
                band = moving[a.band_part % len(moving)]
                m.geom_matid[band] = self._mat["scene_band"]
                m.geom_rgba[band] = a.band_rgba
            m.geom_matid[self.static_parts] = self._mat["scene_base"]
            m.geom_rgba[self.static_parts] = a.base_rgba
        c = self.camera
        rot = Rotation.from_rotvec(np.asarray(spec.camera_rotvec, dtype=np.float64)).as_matrix() @ c.gl_rotation()
        m.cam_pos[self._cam] = np.asarray(c.position, float) + spec.camera_shift
        m.cam_quat[self._cam] = _quat_from_matrix(rot)
        m.cam_fovy[self._cam] = c.fovy_deg + spec.fov_delta_deg
        self._empty = np.asarray(spec.empty_rgb, np.uint8)
        # A far wall in the empty colour behind everything, whenever the scene has planes.
        self._sky_on = bool(spec.backdrops) or spec.table is not None
        sky = self._sky
        if self._sky_on:
            view = c.forward
            m.geom_group[sky] = VISIBLE_GROUP
            m.geom_pos[sky] = aim_point(c) + 3.0 * view
            m.geom_quat[sky] = _plane_quat(-view, 0.0)
            m.geom_rgba[sky] = (*(self._empty / 255.0), 1.0)
            m.mat_rgba[m.geom_matid[sky]] = m.geom_rgba[sky]
        else:
            m.geom_group[sky] = HIDDEN_GROUP

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray, float]:
        """The rendered camera now: position (3,), camera-to-world rotation (3, 3; OpenGL axes), fovy (deg)."""
        m = self.model
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, m.cam_quat[self._cam])
        return m.cam_pos[self._cam].copy(), rot.reshape(3, 3), float(m.cam_fovy[self._cam])

    # -- rendering ---------------------------------------------------------------------------------------
    def _make_current(self) -> None:
        self._gl.make_current()

    def _open(self) -> None:
        if self._ctx is not None:
            return
        if mujoco.GLContext is None:
            raise RuntimeError("MuJoCo has no OpenGL backend: set MUJOCO_GL=egl or osmesa before importing it")
        self._gl = mujoco.GLContext(self.side, self.side)
        self._gl.make_current()
        self._ctx = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(self.model, maxgeom=max(256, 2 * self.model.ngeom))
        self._scene.flags[_SKYBOX] = 0
        self._vcam = mujoco.MjvCamera()
        self._vcam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._vcam.fixedcamid = self._cam
        self._uploaded.clear()  # the context holds the compiled textures: upload the current ones again
        for k in range(len(self._planes)):
            mujoco.mjr_uploadTexture(self.model, self._ctx, self._plane_tex[k])

    def _metric_depth(self, zbuf: np.ndarray) -> np.ndarray:
        extent = self.model.stat.extent
        znear = self.model.vis.map.znear * extent
        zfar = self.model.vis.map.zfar * extent
        c = 0.5 * (zfar + znear) / (zfar - znear) - 0.5
        d = (zfar * znear) / (zfar - znear)
        return (d / (zbuf.astype(np.float64) + c)).astype(np.float32)

    def _ids(self, size: int) -> tuple[np.ndarray, np.ndarray]:
        """Segmentation pass at ``size`` x ``size`` (same view): geom ids (top row first) and raw zbuf."""
        scene, rect = self._scene, mujoco.MjrRect(0, 0, size, size)
        ids = np.empty((size, size, 3), np.uint8)
        zbuf = np.empty((size, size), np.float32)
        flags = scene.flags.copy()
        try:
            scene.flags[_SEGMENT] = 1
            scene.flags[_IDCOLOR] = 1
            scene.flags[_SHADOW] = 0
            mujoco.mjr_render(rect, scene, self._ctx)
            mujoco.mjr_readPixels(ids, zbuf, rect, self._ctx)
        finally:
            np.copyto(scene.flags, flags)
        seg = ids.astype(np.int32)
        seg = seg[..., 0] + (seg[..., 1] << 8) + (seg[..., 2] << 16)
        lut = np.full(scene.ngeom + 2, -1, dtype=np.int32)
        for g in scene.geoms[: scene.ngeom]:
            if g.segid >= 0 and g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                lut[g.segid + 1] = g.objid
        return np.flipud(lut[np.clip(seg, 0, len(lut) - 1)]), np.flipud(zbuf)

    def pose(self, q: np.ndarray) -> None:
        """Set the robot's joints (qpos) and place everything (mj_forward)."""
        self.data.qpos[:] = np.asarray(q, np.float64)
        mujoco.mj_forward(self.model, self.data)

    def render(self, q: np.ndarray, spec: SceneSpec) -> SceneRender:
        """Dress the model with ``spec``, pose the robot at ``q`` and render the lit and segmentation passes."""
        self._open()
        self._make_current()
        self.apply(spec)
        self.pose(q)
        scene = self._scene
        scene.flags[_SHADOW] = 1
        mujoco.mjv_updateScene(self.model, self.data, self.option, None, self._vcam,
                               mujoco.mjtCatBit.mjCAT_ALL, scene)
        rect = mujoco.MjrRect(0, 0, self.side, self.side)
        rgb = np.empty((self.side, self.side, 3), np.uint8)
        mujoco.mjr_render(rect, scene, self._ctx)
        mujoco.mjr_readPixels(rgb, None, rect, self._ctx)
        rgb = np.flipud(rgb).copy()
        if self.mask_size == self.side:
            geom_id, zbuf = self._ids(self.side)
            rgb[geom_id < 0] = self._empty
        else:
            if not self._sky_on:  # empty pixels exist only without the far wall: find them at full size
                full, _ = self._ids(self.side)
                rgb[full < 0] = self._empty
            geom_id, zbuf = self._ids(self.mask_size)
        empty = geom_id < 0
        depth = self._metric_depth(zbuf)
        depth[empty] = np.inf
        robot = self.is_movable[np.maximum(geom_id, 0)] & ~empty
        return SceneRender(rgb=rgb, geom_id=geom_id, depth=depth, robot=robot)

    def visible_robot(self, q: np.ndarray, spec: SceneSpec) -> np.ndarray:
        """(M, M) bool: the robot's visible moving parts at ``q`` in ``spec``, from the segmentation pass alone
        (no lit pass: what a redraw until the scene covers the wanted share of the robot needs); the same mask
        as :meth:`render`'s."""
        self._open()
        self._make_current()
        self.apply(spec)
        self.pose(q)
        mujoco.mjv_updateScene(self.model, self.data, self.option, None, self._vcam,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        ids, _ = self._ids(self.mask_size)
        return self.is_movable[np.maximum(ids, 0)] & (ids >= 0)

    def robot_only_mask(self, size: int | None = None) -> np.ndarray:
        """(size, size) bool (default the mask size): the moving parts with every scene part hidden, same
        pose and camera as the last :meth:`render` (how much of the robot the scene covers)."""
        self._open()
        self._make_current()
        m = self.model
        groups = m.geom_group.copy()
        try:
            m.geom_group[self.scene_geoms] = HIDDEN_GROUP
            mujoco.mjv_updateScene(m, self.data, self.option, None, self._vcam, mujoco.mjtCatBit.mjCAT_ALL,
                                   self._scene)
            ids, _ = self._ids(size or self.mask_size)
        finally:
            m.geom_group[:] = groups
        return self.is_movable[np.maximum(ids, 0)] & (ids >= 0)

    def close(self) -> None:
        if self._ctx is not None:
            self._make_current()
            self._ctx.free()
            self._ctx = None
            self._gl.free()
            self._gl = None

    def __del__(self) -> None:
        try:  # noqa: SIM105 - the GL library may be gone at interpreter shutdown
            self.close()
        except Exception:  # noqa: BLE001
            pass


__all__ = ["SceneRender", "SceneRenderer"]
