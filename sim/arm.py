"""The simulated arm: renders (RGB, masks, depth) and exact ground truth for a joint configuration.

The robot is the project's 4-DOF arm (``sim/arm.xml``) or any URDF/MJCF file (``sim.robot``); ``q`` holds
its moving joints (2 to 7 of them) in order, within the robot's ``joint_limits``.

Units are metres and radians, world frame with +z up; the camera is :class:`sim.camera.CameraSpec`.
Rendering uses one reusable ``OffscreenRenderer`` per simulator and process, created on first use, so the
object pickles (only the variant, resolution and camera travel) and works again in DataLoader workers.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.camera import CameraSpec
from sim.damage import check_variant
from sim.geometry import max_local_extent
from sim.render_gl import OffscreenRenderer
from sim.robot import EE_SITE, RobotOptions, camera_name, joint_table, robot_spec
from sim.robot_geometry import InsideTest, geom_corners_world, surface_samples

JOINT_LIMITS = np.array([[-math.pi / 2, math.pi / 2]] * 4, dtype=np.float64)
JOINT_LIMITS.setflags(write=False)
# Tolerance on the limits so that float32 copies of ±pi/2 (1.5707964) still pass; values are then clipped.
_LIMIT_TOL = 1e-6

# A sphere holding every movable-link point of every variant in every pose (checked in tests/sim).
WORKSPACE_CENTER = np.zeros(3, dtype=np.float64)
WORKSPACE_CENTER.setflags(write=False)
WORKSPACE_RADIUS = 0.27

DEFAULT_CAMERA = CameraSpec()

# Renderers inherited through fork belong to the parent's GL context: keep them alive, never close them here.
_INHERITED_RENDERERS: list[OffscreenRenderer] = []
# The process that first opened a GL context. Mesa's worker threads do not survive fork, so a forked child
# of it can only render when llvmpipe runs single-threaded (LP_NUM_THREADS=0, the default sim/ sets).
_GL_PID: int | None = None

# Randomness: an int seed or a numpy Generator; a torch.Generator is accepted too (see numpy_rng).
Rng = int | np.random.Generator


@dataclass
class RenderOutput:
    """One rendered frame (or, from ``render_many``, N frames with a leading N axis).

    rgb: (H, W, 3) uint8. robot_mask: (H, W) bool, movable links (and the base when the robot's
    ``mask_base``). geometry_mask: (H, W) bool, every rendered part (links and base). base_mask: (H, W) bool,
    the static base alone (links that never move). depth: (H, W) float32 metres along the camera's viewing axis
    (z-depth, not ray length); ``inf`` where no geometry is hit.
    """

    rgb: np.ndarray
    robot_mask: np.ndarray
    geometry_mask: np.ndarray
    depth: np.ndarray
    base_mask: np.ndarray | None = None


def check_resolution(resolution: object) -> int:
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) or resolution <= 0:
        raise ValueError(f"resolution must be a positive int (pixels per side), got {resolution!r}")
    return int(resolution)


def check_joint_angles(q: object, limits: np.ndarray = JOINT_LIMITS) -> np.ndarray:
    """(N,) float64 joint angles in radians within ``limits`` (N, 2) (default: the project's arm), or
    ValueError."""
    n = len(limits)
    try:
        arr = np.asarray(q, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"q must be {n} joint angles in radians, got {q!r}") from None
    if arr.shape != (n,):
        raise ValueError(f"q must have shape ({n},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"q must be finite, got {arr.tolist()}")
    lo, hi = limits[:, 0], limits[:, 1]
    bad = np.flatnonzero((arr < lo - _LIMIT_TOL) | (arr > hi + _LIMIT_TOL))
    if bad.size:
        j = int(bad[0])
        raise ValueError(f"q[{j}] = {arr[j]:.6g} rad is outside the joint range [{lo[j]:.6g}, {hi[j]:.6g}]")
    return np.clip(arr, lo, hi)


def numpy_rng(rng: object) -> np.random.Generator:
    """A numpy Generator from a seed, a numpy Generator or a torch.Generator (which advances)."""
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        return np.random.default_rng(int(rng))
    if type(rng).__name__ == "Generator" and type(rng).__module__.startswith("torch"):
        import torch

        return np.random.default_rng(int(torch.randint(0, 2**62, (1,), generator=rng).item()))
    raise ValueError(f"rng must be an int seed, numpy.random.Generator or torch.Generator, got {rng!r}")


class ArmSimulator:
    """The arm of one damage variant seen by one camera.

    Args:
        variant: ``intact`` | ``short_link`` | ``bent_link`` | ``no_end_effector`` (see :mod:`sim.damage`;
            it replaces ``robot.variant``).
        resolution: image side in pixels (square images).
        camera: the camera; defaults to FFKSM's (1, 0, 0) looking at the origin, fovy 42 degrees.
        robot: which robot (``sim.robot.RobotOptions``); None: the project's 4-DOF arm.
    """

    def __init__(
        self,
        variant: str = "intact",
        resolution: int = 100,
        camera: CameraSpec | None = None,
        robot: RobotOptions | None = None,
    ) -> None:
        self.variant = check_variant(variant)
        self.robot = dataclasses.replace(robot or RobotOptions(), variant=self.variant)
        self.resolution = check_resolution(resolution)
        base_camera = DEFAULT_CAMERA if camera is None else camera
        if not isinstance(base_camera, CameraSpec):
            raise ValueError(f"camera must be a sim.camera.CameraSpec, got {camera!r}")
        self.camera = base_camera.with_resolution(self.resolution)
        self.model = robot_spec(self.robot).compile()
        self.joints = joint_table(self.model, self.robot)
        self.joint_limits = self.joints.limits
        self.joint_limits.setflags(write=False)
        self.n_joints = len(self.joints.names)
        self.joint_names = self.joints.names
        self.data = mujoco.MjData(self.model)
        self._setup_model()
        self._renderer: OffscreenRenderer | None = None
        self._renderer_pid: int | None = None

    def _setup_model(self) -> None:
        m = self.model
        self._cam_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, camera_name(self.robot))
        # The CameraSpec is the single truth for the view: write it into the model.
        self.camera.write_mujoco(m, self._cam_id)
        # A framebuffer of exactly the image size: larger ones are cleared every frame for nothing.
        m.vis.global_.offwidth = self.resolution
        m.vis.global_.offheight = self.resolution
        ee_name = "ee_tip" if self.robot.is_default_arm else EE_SITE
        self._ee_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, ee_name)
        movable_body = m.body_weldid != 0
        rendered = m.geom_group <= 2
        self._is_movable = movable_body[m.geom_bodyid] & rendered
        self._is_base = ~movable_body[m.geom_bodyid] & rendered & (m.geom_type != mujoco.mjtGeom.mjGEOM_PLANE)
        self.movable_geom_ids = np.flatnonzero(self._is_movable).astype(np.int32)
        self.base_geom_ids = np.flatnonzero(self._is_base).astype(np.int32)
        self._in_mask = self._is_movable | (self._is_base if self.robot.mask_base else False)
        self._inside = InsideTest(m)
        # Adjacency on the kinematic chain, with every static body standing for the world.
        weld = m.body_weldid
        self._parent_weld = weld[m.body_parentid]
        self._static_body = ~movable_body
        nb = m.nbody
        self._forbidden = np.array(
            [[self._bad_contact(a, b) for b in range(nb)] for a in range(nb)], dtype=bool
        )
        if not self.robot.is_default_arm:
            # CAD collision meshes often overlap where links meet: pairs already touching at rest are allowed.
            self.data.qpos[:] = self.joints.rest_qpos
            mujoco.mj_kinematics(m, self.data)
            mujoco.mj_collision(m, self.data)
            for a, b in np.asarray(self.data.contact.geom[: self.data.ncon]).reshape(-1, 2):
                ba, bb = m.geom_bodyid[a], m.geom_bodyid[b]
                self._forbidden[ba, bb] = self._forbidden[bb, ba] = False
        self._scene_option = mujoco.MjvOption()
        self._scene_option.geomgroup[:] = [1, 1, 1, 0, 0, 0]
        self._scene_option.sitegroup[:] = 0

    # -- pickling: the model and renderer are rebuilt on the other side ---------------------------------
    def __getstate__(self) -> dict:
        return {"variant": self.variant, "resolution": self.resolution, "camera": self.camera, "robot": self.robot}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["variant"], state["resolution"], state["camera"], state.get("robot"))

    def check_q(self, q: object) -> np.ndarray:
        """(N,) float64 joint angles of this robot within its ``joint_limits``, or ValueError."""
        return check_joint_angles(q, self.joint_limits)

    # -- kinematics and ground truth ----------------------------------------------------------------------
    def _pose(self, q: object, stage: str = "kinematics") -> None:
        """Set ``q`` and compute frames (``kinematics``), plus contacts (``collision``), or everything
        rendering needs (``render``: mj_forward, without which cameras and lights are not placed)."""
        qpos = self.joints.rest_qpos.copy()
        qpos[self.joints.qpos_adr] = self.check_q(q)
        self.data.qpos[:] = qpos
        if stage == "render":
            mujoco.mj_forward(self.model, self.data)
            return
        mujoco.mj_kinematics(self.model, self.data)
        if stage == "collision":
            mujoco.mj_collision(self.model, self.data)

    def end_effector(self, q: object) -> np.ndarray:
        """(3,) float32 world position (m) of the ``ee_tip`` site."""
        self._pose(q)
        return self.data.site_xpos[self._ee_site].astype(np.float32)

    def surface_points(self, q: object, n: int, rng: Rng = 0) -> np.ndarray:
        """(n, 3) float32 world points (m) uniform by area on the outer surface of the movable links.

        ``rng``: int seed, numpy Generator or torch.Generator.
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n <= 0:
            raise ValueError(f"n must be a positive int, got {n!r}")
        gen = numpy_rng(rng)
        self._pose(q)
        pts = surface_samples(self.model, self.data, self.movable_geom_ids, int(n), gen)
        return pts.astype(np.float32)

    def inside(self, q: object, points: object) -> np.ndarray:
        """(N,) bool: which world points (N, 3), in metres, lie inside or on a movable link at ``q``."""
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
        self._pose(q)
        return self._inside.inside(self.data, self.movable_geom_ids, pts)

    def _bad_contact(self, b1: int, b2: int) -> bool:
        if self._static_body[b1] and self._static_body[b2]:
            return False
        w = self.model.body_weldid
        return not (w[b1] == self._parent_weld[b2] or w[b2] == self._parent_weld[b1])

    def _forbidden_contacts(self, q: object) -> np.ndarray:
        """(K, 2) geom ids of the contacts at ``q`` that make it invalid."""
        self._pose(q, "collision")
        if self.data.ncon == 0:
            return np.zeros((0, 2), dtype=np.int64)
        geoms = np.asarray(self.data.contact.geom).reshape(-1, 2)
        bodies = self.model.geom_bodyid[geoms]
        return geoms[self._forbidden[bodies[:, 0], bodies[:, 1]]]

    def collisions(self, q: object) -> list[tuple[str, str]]:
        """Names of the geom pairs in a forbidden contact at ``q``: two non-adjacent movable links, or a
        movable link and the ground or base (the turret, which sits on the base, may touch it)."""
        return [
            (self.model.geom(int(a)).name, self.model.geom(int(b)).name)
            for a, b in self._forbidden_contacts(q)
        ]

    def is_valid(self, q: object) -> bool:
        """True when ``q`` has no forbidden contact (see :meth:`collisions`)."""
        return len(self._forbidden_contacts(q)) == 0

    def sample_valid_poses(self, n: int, rng: Rng = 0) -> np.ndarray:
        """(n, N) float32 poses drawn uniformly within ``joint_limits``, invalid ones rejected."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"n must be a non-negative int, got {n!r}")
        gen = numpy_rng(rng)
        out: list[np.ndarray] = []
        lim, k = self.joint_limits, self.n_joints
        tries = 0
        while len(out) < n:
            tries += 1
            if tries > 200 and not out:
                raise ValueError(
                    f"no valid pose of {self.robot.path or 'the arm'} in {tries * 16} draws: every pose collides "
                    "(check data.joint_limits and the robot's collision geometry)"
                )
            for q in gen.uniform(lim[:, 0], lim[:, 1], (max(16, 2 * (n - len(out))), k)):
                q32 = q.astype(np.float32)
                if self.is_valid(q32):
                    out.append(q32)
                    if len(out) == n:
                        break
        return np.stack(out) if out else np.zeros((0, k), dtype=np.float32)

    @property
    def workspace(self) -> tuple[np.ndarray, float]:
        """(centre (3,), radius) of a sphere holding every movable-link point of this variant in every pose.

        The project's arm: the yaw and first pitch axes meet at the root's origin, and rotations keep lengths,
        so a point's distance from it is at most the chain of body offsets plus the point's offset in its own
        body. A robot file (moved so its shoulder is at the origin): the farthest corner of any rendered
        geom's bounding box from the origin over 2,000 random poses, the base included when it is in the
        mask, plus 5 %.
        """
        if not self.robot.is_default_arm:
            return self._sampled_workspace()
        m = self.model
        reach = np.zeros(m.nbody)
        root = None
        for b in range(1, m.nbody):
            if self._static_body[b]:
                continue
            parent = m.body_parentid[b]
            if self._static_body[parent]:
                root = b if root is None else root
            else:
                reach[b] = reach[parent] + float(np.linalg.norm(m.body_pos[b]))
        radius = 0.0
        for g in self.movable_geom_ids:
            b = m.geom_bodyid[g]
            extent = max_local_extent(int(m.geom_type[g]), m.geom_size[g], m.geom_pos[g], m.geom_quat[g])
            radius = max(radius, reach[b] + extent)
        return m.body_pos[root].astype(np.float64).copy(), radius

    def _sampled_workspace(self) -> tuple[np.ndarray, float]:
        if getattr(self, "_workspace_cache", None) is None:
            gen = np.random.default_rng(0)
            lim = self.joint_limits
            geoms = np.flatnonzero(self._in_mask)
            far = 0.0
            for q in gen.uniform(lim[:, 0], lim[:, 1], (2000, self.n_joints)):
                self._pose(q)
                corners = geom_corners_world(self.model, self.data, geoms)
                far = max(far, float(np.linalg.norm(corners, axis=1).max()))
            self._workspace_cache = (np.zeros(3), 1.05 * far)
        centre, radius = self._workspace_cache
        return centre.copy(), radius

    # -- rendering ---------------------------------------------------------------------------------------
    def _get_renderer(self) -> OffscreenRenderer:
        global _GL_PID
        pid = os.getpid()
        if _GL_PID not in (None, pid) and os.environ.get("LP_NUM_THREADS") != "0":
            raise RuntimeError(
                f"process {pid} was forked after its parent rendered and LP_NUM_THREADS="
                f"{os.environ.get('LP_NUM_THREADS')!r}, so Mesa would hang: use LP_NUM_THREADS=0 or 'spawn'"
            )
        if self._renderer is not None and self._renderer_pid != pid:
            _INHERITED_RENDERERS.append(self._renderer)
            self._renderer = None
        if self._renderer is None:
            try:
                self._renderer = OffscreenRenderer(
                    self.model, self.resolution, self._cam_id, self._scene_option
                )
            except mujoco.FatalError as err:
                raise RuntimeError(
                    f"MuJoCo found no OpenGL context (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}): set "
                    "MUJOCO_GL=egl or osmesa before anything imports mujoco (importing sim first does)"
                ) from err
            _GL_PID = pid
            self._renderer_pid = pid
        return self._renderer

    def render(self, q: object) -> RenderOutput:
        """Render one pose from the camera; see :class:`RenderOutput` for the arrays."""
        self._pose(q, "render")
        rgb, geom_id, depth = self._get_renderer().render(self.data)
        geometry = geom_id >= 0
        ids = np.maximum(geom_id, 0)
        robot = self._in_mask[ids] & geometry
        base = self._is_base[ids] & geometry
        depth[~geometry] = np.inf
        return RenderOutput(rgb=rgb, robot_mask=robot, geometry_mask=geometry, depth=depth, base_mask=base)

    def render_many(self, qs: Iterable[object], progress: bool = False) -> RenderOutput:
        """Render a sequence of poses; every array gains a leading N axis. ``progress`` shows a rich bar."""
        qs = list(qs)
        if not qs:
            raise ValueError("render_many needs at least one pose, got none")
        it: Iterable[object] = qs
        if progress:
            from rich.progress import track

            it = track(qs, description=f"rendering {self.variant}", total=len(qs))
        frames = [self.render(q) for q in it]
        return RenderOutput(
            rgb=np.stack([f.rgb for f in frames]),
            robot_mask=np.stack([f.robot_mask for f in frames]),
            geometry_mask=np.stack([f.geometry_mask for f in frames]),
            depth=np.stack([f.depth for f in frames]),
            base_mask=np.stack([f.base_mask for f in frames]),
        )

    def close(self) -> None:
        """Free the renderer (a later render creates a new one)."""
        if self._renderer is not None:
            if self._renderer_pid == os.getpid():
                self._renderer.close()
            else:
                _INHERITED_RENDERERS.append(self._renderer)
        self._renderer = None
        self._renderer_pid = None

    def __enter__(self) -> ArmSimulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        # At interpreter shutdown the GL library (and module globals such as contextlib) may already be gone.
        try:  # noqa: SIM105 - contextlib may be gone at shutdown
            self.close()
        except Exception:  # noqa: BLE001
            pass

    def __repr__(self) -> str:
        robot = "" if self.robot.is_default_arm else f", robot={self.robot.path!r}"
        return f"ArmSimulator(variant={self.variant!r}, resolution={self.resolution}{robot})"


def sample_valid_poses(n: int, rng: Rng = 0, variant: str = "intact") -> np.ndarray:
    """(n, 4) float32 valid poses of ``variant``, uniform within ``JOINT_LIMITS`` after rejection."""
    return ArmSimulator(variant).sample_valid_poses(n, rng)
