"""The simulated 4-DOF arm: renders (RGB, masks, depth) and exact ground truth for a joint configuration.

Units are metres and radians, world frame with +z up; the camera is :class:`sim.camera.CameraSpec`.
Rendering uses one reusable ``OffscreenRenderer`` per simulator and process, created on first use, so the
object pickles (only the variant, resolution and camera travel) and works again in DataLoader workers.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.camera import CameraSpec
from sim.geometry import max_local_extent, sample_union_surface, signed_distance
from sim.render_gl import OffscreenRenderer
from sim.variants import check_variant, load_model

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

    rgb: (H, W, 3) uint8. robot_mask: (H, W) bool, movable links only. geometry_mask: (H, W) bool, every
    rendered part (links and the white base). depth: (H, W) float32 metres along the camera's viewing axis
    (z-depth, not ray length); ``inf`` where no geometry is hit.
    """

    rgb: np.ndarray
    robot_mask: np.ndarray
    geometry_mask: np.ndarray
    depth: np.ndarray


def check_resolution(resolution: object) -> int:
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) or resolution <= 0:
        raise ValueError(f"resolution must be a positive int (pixels per side), got {resolution!r}")
    return int(resolution)


def check_joint_angles(q: object) -> np.ndarray:
    """(4,) float64 joint angles in radians within ``JOINT_LIMITS``, or ValueError."""
    try:
        arr = np.asarray(q, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"q must be 4 joint angles in radians, got {q!r}") from None
    if arr.shape != (4,):
        raise ValueError(f"q must have shape (4,), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"q must be finite, got {arr.tolist()}")
    lo, hi = JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1]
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
        variant: ``intact`` | ``short_link`` | ``bent_link`` | ``no_end_effector`` (see ``sim.variants``).
        resolution: image side in pixels (square images).
        camera: the camera; defaults to FFKSM's (1, 0, 0) looking at the origin, fovy 42 degrees.
    """

    def __init__(
        self, variant: str = "intact", resolution: int = 100, camera: CameraSpec | None = None
    ) -> None:
        self.variant = check_variant(variant)
        self.resolution = check_resolution(resolution)
        base_camera = DEFAULT_CAMERA if camera is None else camera
        if not isinstance(base_camera, CameraSpec):
            raise ValueError(f"camera must be a sim.camera.CameraSpec, got {camera!r}")
        self.camera = base_camera.with_resolution(self.resolution)
        self.model = load_model(self.variant)
        self.data = mujoco.MjData(self.model)
        self._setup_model()
        self._renderer: OffscreenRenderer | None = None
        self._renderer_pid: int | None = None

    def _setup_model(self) -> None:
        m = self.model
        self._cam_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "main")
        # The CameraSpec is the single truth for the view: write it into the model.
        self.camera.write_mujoco(m, self._cam_id)
        # A framebuffer of exactly the image size: larger ones are cleared every frame for nothing.
        m.vis.global_.offwidth = self.resolution
        m.vis.global_.offheight = self.resolution
        self._ee_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ee_tip")
        movable_body = m.body_weldid != 0
        self._is_movable = movable_body[m.geom_bodyid]
        self.movable_geom_ids = np.flatnonzero(self._is_movable).astype(np.int32)
        # Adjacency on the kinematic chain, with every static body standing for the world.
        weld = m.body_weldid
        self._parent_weld = weld[m.body_parentid]
        self._static_body = ~movable_body
        nb = m.nbody
        self._forbidden = np.array(
            [[self._bad_contact(a, b) for b in range(nb)] for a in range(nb)], dtype=bool
        )
        self._scene_option = mujoco.MjvOption()
        self._scene_option.geomgroup[:] = [1, 1, 1, 0, 0, 0]
        self._scene_option.sitegroup[:] = 0

    # -- pickling: the model and renderer are rebuilt on the other side ---------------------------------
    def __getstate__(self) -> dict:
        return {"variant": self.variant, "resolution": self.resolution, "camera": self.camera}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["variant"], state["resolution"], state["camera"])

    # -- kinematics and ground truth ----------------------------------------------------------------------
    def _pose(self, q: object, stage: str = "kinematics") -> None:
        """Set ``q`` and compute frames (``kinematics``), plus contacts (``collision``), or everything
        rendering needs (``render``: mj_forward, without which cameras and lights are not placed)."""
        self.data.qpos[:] = check_joint_angles(q)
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
        ids = self.movable_geom_ids
        pts = sample_union_surface(
            self.model.geom_type[ids],
            self.model.geom_size[ids],
            self.data.geom_xpos[ids],
            self.data.geom_xmat[ids].reshape(-1, 3, 3),
            int(n),
            gen,
        )
        return pts.astype(np.float32)

    def inside(self, q: object, points: object) -> np.ndarray:
        """(N,) bool: which world points (N, 3), in metres, lie inside or on a movable link at ``q``."""
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
        self._pose(q)
        m, d = self.model, self.data
        out = np.zeros(len(pts), dtype=bool)
        for g in self.movable_geom_ids:
            local = (pts - d.geom_xpos[g]) @ d.geom_xmat[g].reshape(3, 3)
            out |= signed_distance(int(m.geom_type[g]), m.geom_size[g], local) <= 0
        return out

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
        """(n, 4) float32 poses drawn uniformly within ``JOINT_LIMITS``, invalid ones rejected."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"n must be a non-negative int, got {n!r}")
        gen = numpy_rng(rng)
        out: list[np.ndarray] = []
        while len(out) < n:
            for q in gen.uniform(JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1], (max(16, 2 * (n - len(out))), 4)):
                q32 = q.astype(np.float32)
                if self.is_valid(q32):
                    out.append(q32)
                    if len(out) == n:
                        break
        return np.stack(out) if out else np.zeros((0, 4), dtype=np.float32)

    @property
    def workspace(self) -> tuple[np.ndarray, float]:
        """(centre (3,), radius) of a sphere holding every movable-link point of this variant in every pose.

        The yaw and first pitch axes meet at the root's origin, and rotations keep lengths, so a point's
        distance from it is at most the chain of body offsets plus the point's offset in its own body.
        """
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
        robot = self._is_movable[np.maximum(geom_id, 0)] & geometry
        depth[~geometry] = np.inf
        return RenderOutput(rgb=rgb, robot_mask=robot, geometry_mask=geometry, depth=depth)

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
        return f"ArmSimulator(variant={self.variant!r}, resolution={self.resolution})"


def sample_valid_poses(n: int, rng: Rng = 0, variant: str = "intact") -> np.ndarray:
    """(n, 4) float32 valid poses of ``variant``, uniform within ``JOINT_LIMITS`` after rejection."""
    return ArmSimulator(variant).sample_valid_poses(n, rng)
