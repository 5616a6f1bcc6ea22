"""Any arm as the simulator's robot: the project's own arm or a user's URDF/MJCF, dressed for the study.

One function, :func:`robot_spec`, returns the MuJoCo spec (``MjSpec``; ``.to_xml()`` gives MJCF text) of the
robot a config asks for, so the simulator and the scenes that embed the robot agree on it. A robot file is
*dressed* the same way as ``sim/arm.xml``: the project's materials (matte black links; the static base white,
or black when the base belongs to the mask, ``mask_base``), no file lights, a headlight, no shadows, the
camera ``selfmodel_main`` (placed later from a :class:`sim.camera.CameraSpec`), a collision-only floor under
the base, and a site at the end-effector. Visual geoms render; collision geoms collide (a link without visual
geoms renders its collision geoms). The robot is moved so that its *shoulder* (where the first two joint axes
meet, else the first joint's anchor) sits at the world origin, where FFKSM's camera looks and where the
self-model's workspace sphere is centred.

:class:`RobotOptions` carries the choices (``data.robot``, ``data.joints``, ``data.joint_limits``,
``data.rest``, ``data.mask_base``, ``data.variant``, ``data.variant_link``); :func:`joint_table` reads the
moving joints of a compiled model.

Example:
    >>> spec = robot_spec(RobotOptions(path="arm.urdf", joint_limits=((-1.57, 1.57),)))  # doctest: +SKIP
    >>> model = spec.compile()  # doctest: +SKIP
"""

from __future__ import annotations

import hashlib
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from sim.damage import apply_variant, check_variant, find_link
from sim.robot_files import robot_file_text

ARM_XML = Path(__file__).with_name("arm.xml")
CAMERA_NAME = "selfmodel_main"
EE_SITE = "selfmodel_ee"
LINK_RGBA = (0.06, 0.06, 0.06, 1.0)
BASE_RGBA = (1.0, 1.0, 1.0, 1.0)
DEFAULT_GEOM_RGBA = (0.5, 0.5, 0.5, 1.0)  # MuJoCo's default: a geom with it shows its material's colour
_MOVING = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


@dataclass(frozen=True)
class RobotOptions:
    """Which robot the simulator builds.

    Attributes:
        path: a URDF (``.urdf``) or MJCF (``.xml``) file; None: the project's 4-DOF arm (``sim/arm.xml``).
        variant: ``intact`` | ``short_link`` | ``bent_link`` | ``no_end_effector`` (see :mod:`sim.damage`;
            they shorten, bend or remove ``variant_link``).
        variant_link: the link (body) a damage variant alters on a file robot; None: ``short_link`` alters
            the second-last moving link with geometry, the others the last.
        joints: names of the moving joints that form ``q``, in this order; None: every moving joint, in
            the file's order. The others stay at ``rest``.
        joint_limits: ``[lo, hi]`` radians (metres for slide joints) per joint of ``q``; an entry None keeps
            the file's. Required for joints without limits (URDF ``continuous``).
        rest: the value of every moving joint of the file (file order) when not in ``q``; None: 0 clipped
            into its limits.
        mask_base: the static base (links that never move) belongs to the robot mask (drawn black); False:
            it is drawn white and left out (the project's arm and the paper).
        package_dirs: folders holding ROS packages, for ``package://NAME/...`` mesh URIs.
        ee_body: the body whose origin is the end-effector; None: the ``ee_tip`` site, else the deepest
            moving body.
    """

    path: str | None = None
    variant: str = "intact"
    variant_link: str | None = None
    joints: tuple[str, ...] | None = None
    joint_limits: tuple[tuple[float, float] | None, ...] | None = None
    rest: tuple[float, ...] | None = None
    mask_base: bool = False
    package_dirs: tuple[str, ...] = ()
    ee_body: str | None = None

    def __post_init__(self) -> None:
        check_variant(self.variant)
        if self.joints is not None:
            object.__setattr__(self, "joints", tuple(str(j) for j in self.joints))
        if self.joint_limits is not None:
            object.__setattr__(self, "joint_limits", tuple(_limit_pair(i, v) for i, v in enumerate(self.joint_limits)))
        if self.rest is not None:
            object.__setattr__(self, "rest", tuple(float(v) for v in self.rest))
        object.__setattr__(self, "package_dirs", tuple(str(p) for p in self.package_dirs))
        object.__setattr__(self, "mask_base", bool(self.mask_base))

    @property
    def is_default_arm(self) -> bool:
        return self.path is None


def _limit_pair(i: int, value) -> tuple[float, float] | None:
    if value is None:
        return None
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"data.joint_limits[{i}] must be [lo, hi] (radians) or null, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo >= hi:
        raise ValueError(f"data.joint_limits[{i}] = [{lo}, {hi}] needs finite lo < hi")
    return lo, hi


# -- reading joints -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class JointTable:
    """The joints that form ``q`` in a compiled model.

    Attributes:
        names: (N,) joint names in ``q`` order. ids: (N,) MuJoCo joint ids. qpos_adr: (N,) their qpos slots.
        limits: (N, 2) float64 [lo, hi]. rest_qpos: (nq,) float64 qpos with every joint at rest.
    """

    names: tuple[str, ...]
    ids: np.ndarray
    qpos_adr: np.ndarray
    limits: np.ndarray
    rest_qpos: np.ndarray


def joint_table(model: mujoco.MjModel, options: RobotOptions) -> JointTable:
    """The moving joints of ``model`` chosen by ``options`` with their limits and the rest pose.

    Raises:
        ValueError: a free or ball joint, an unknown joint name, a joint without limits and no
            ``joint_limits`` entry, a wrong count of limits or rest values (one line naming the key).
    """
    moving = []
    for j in range(model.njnt):
        jtype = int(model.jnt_type[j])
        if jtype not in _MOVING:
            kind = "free" if jtype == int(mujoco.mjtJoint.mjJNT_FREE) else "ball"
            raise ValueError(
                f"data.robot: joint {model.joint(j).name or j!r} is a {kind} joint; only revolute/continuous "
                "(hinge) and prismatic (slide) joints are supported (fix the base to the world)"
            )
        moving.append(j)
    names_all = [model.joint(j).name or f"joint{j}" for j in moving]
    if options.joints is None:
        chosen = moving
    else:
        if not options.joints:
            raise ValueError("data.joints is empty; name at least one joint or use null for all")
        chosen = []
        for name in options.joints:
            if name not in names_all:
                raise ValueError(f"data.joints: no joint {name!r} in the robot; it has {', '.join(names_all)}")
            chosen.append(moving[names_all.index(name)])
        if len(set(chosen)) != len(chosen):
            raise ValueError(f"data.joints names a joint twice: {list(options.joints)}")
    n = len(chosen)
    if not 1 <= n <= 7:
        raise ValueError(f"the robot has {n} moving joints in q; 1 to 7 are supported (choose with data.joints)")
    if options.joint_limits is not None and len(options.joint_limits) != n:
        raise ValueError(f"data.joint_limits has {len(options.joint_limits)} entries for {n} joints ({names_all})")
    limits = np.zeros((n, 2))
    for k, j in enumerate(chosen):
        given = None if options.joint_limits is None else options.joint_limits[k]
        if given is not None:
            limits[k] = given
        elif bool(model.jnt_limited[j]) and model.jnt_range[j, 0] < model.jnt_range[j, 1]:
            limits[k] = model.jnt_range[j]
        else:
            raise ValueError(
                f"joint {model.joint(j).name!r} has no limits in the robot file (URDF continuous); set "
                f"data.joint_limits (one [lo, hi] per joint in q, null to keep the file's)"
            )
    all_limits = {j: (model.jnt_range[j] if model.jnt_limited[j] else np.array([-np.inf, np.inf])) for j in moving}
    for k, j in enumerate(chosen):
        all_limits[j] = limits[k]
    rest = model.qpos0.astype(np.float64).copy()
    if options.rest is not None and len(options.rest) != len(moving):
        raise ValueError(f"data.rest has {len(options.rest)} values for the robot's {len(moving)} moving joints")
    for k, j in enumerate(moving):
        value = 0.0 if options.rest is None else options.rest[k]
        lo, hi = all_limits[j]
        rest[model.jnt_qposadr[j]] = float(np.clip(value, lo, hi))
    ids = np.array(chosen, dtype=np.int64)
    return JointTable(tuple(names_all[moving.index(j)] for j in chosen), ids, model.jnt_qposadr[ids].copy(),
                      limits, rest)


# -- the spec -------------------------------------------------------------------------------------------
def robot_spec(options: RobotOptions | None = None) -> mujoco.MjSpec:
    """The MuJoCo spec of the robot ``options`` describes (the project's arm by default), dressed for the
    study; ``robot_spec(o).to_xml()`` is its MJCF, ``robot_spec(o).compile()`` its model.

    The camera is ``main`` on the project's arm and :data:`CAMERA_NAME` on a file robot (see
    :func:`camera_name`); it still has to be placed from a ``CameraSpec``.
    """
    options = options or RobotOptions()
    if options.is_default_arm:
        spec = mujoco.MjSpec.from_file(str(ARM_XML))
        apply_variant(spec, options.variant, options.variant_link)
        if options.mask_base:
            black = next(m for m in spec.materials if m.name == "black")
            for geom in spec.geoms:
                if geom.name == "base_geom":
                    geom.material = black.name
        return spec
    spec = mujoco.MjSpec.from_string(robot_file_text(options.path, options.package_dirs))
    _choose_rendered_geoms(spec)
    _center_on_shoulder(spec)
    apply_variant(spec, options.variant, options.variant_link)
    _dress(spec, options)
    return spec


def camera_name(options: RobotOptions | None) -> str:
    return "main" if options is None or options.is_default_arm else CAMERA_NAME


def robot_xml(options: RobotOptions | None = None) -> str:
    """The MJCF text of the robot ``options`` describes (what the scenes embed): ``sim/arm.xml`` itself for
    the intact project's arm, else :func:`robot_spec`'s MJCF."""
    options = options or RobotOptions()
    if options.is_default_arm and options.variant == "intact" and not options.mask_base:
        return ARM_XML.read_text()
    return robot_spec(options).to_xml()


def source_fingerprint() -> str:
    """A short hash of everything that decides what the simulator renders: arm.xml and every sim/*.py.

    Render caches keyed on it are invalidated by any change to the model, the variants or the renderer.
    """
    digest = hashlib.sha256()
    for path in [ARM_XML, *sorted(ARM_XML.parent.glob("*.py"))]:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _body_depths(model: mujoco.MjModel) -> np.ndarray:
    depth = np.zeros(model.nbody, dtype=np.int64)
    for b in range(1, model.nbody):
        depth[b] = depth[model.body_parentid[b]] + 1
    return depth


def _choose_rendered_geoms(spec: mujoco.MjSpec) -> None:
    """Visual geoms (no contacts) render in group 0; collision geoms of a link that has visual geoms are
    hidden (group 3) but still collide; a link without visual geoms renders its collision geoms."""
    by_body: dict[str, list] = {}
    for geom in spec.geoms:
        by_body.setdefault(geom.parent.name, []).append(geom)
    for geoms in by_body.values():
        visual = [g for g in geoms if g.contype == 0 and g.conaffinity == 0]
        colliding = [g for g in geoms if not (g.contype == 0 and g.conaffinity == 0)]
        shown = visual or colliding
        for g in geoms:
            g.group = 0 if any(g is s for s in shown) else 3


def _shoulder(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Where the first two moving joints' axes meet (at the model's rest), else the first joint's anchor."""
    joints = [j for j in range(model.njnt) if int(model.jnt_type[j]) in _MOVING]
    if not joints:
        return np.zeros(3)
    a0, p0 = data.xaxis[joints[0]], data.xanchor[joints[0]]
    if len(joints) < 2 or int(model.jnt_type[joints[1]]) != int(mujoco.mjtJoint.mjJNT_HINGE):
        return p0.copy()
    point = closest_point_of_axes(p0, a0, data.xanchor[joints[1]], data.xaxis[joints[1]])
    return p0.copy() if point is None else point


def closest_point_of_axes(p0, a0, p1, a1, tol: float = 1e-4) -> np.ndarray | None:
    """The point where two lines (point, unit direction) meet, or None when they pass farther than ``tol``
    metres apart (or are parallel)."""
    p0, a0, p1, a1 = (np.asarray(v, dtype=np.float64) for v in (p0, a0, p1, a1))
    n = np.cross(a0, a1)
    nn = float(n @ n)
    if nn < 1e-12:
        return None
    d = p1 - p0
    if abs(float(d @ n)) / math.sqrt(nn) > tol:
        return None
    t0 = float(np.cross(d, a1) @ n) / nn
    t1 = float(np.cross(d, a0) @ n) / nn
    return 0.5 * ((p0 + t0 * a0) + (p1 + t1 * a1))


def _center_on_shoulder(spec: mujoco.MjSpec) -> None:
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    c = _shoulder(model, data)
    if not np.any(np.abs(c) > 1e-12):
        return
    for child in spec.worldbody.bodies:
        child.pos = np.asarray(child.pos) - c
    for el in (*spec.worldbody.geoms, *spec.worldbody.sites, *spec.worldbody.cameras, *spec.worldbody.lights):
        el.pos = np.asarray(el.pos) - c


def _dress(spec: mujoco.MjSpec, options: RobotOptions) -> None:
    """The project's look and the parts the simulator needs (camera, floor, end-effector site)."""
    for light in list(spec.lights):
        spec.delete(light)
    vis = spec.visual
    vis.global_.offwidth = vis.global_.offheight = 640
    vis.quality.offsamples = 0
    vis.quality.shadowsize = 0
    vis.headlight.ambient = [0.35, 0.35, 0.35]
    vis.headlight.diffuse = [0.55, 0.55, 0.55]
    vis.headlight.specular = [0.0, 0.0, 0.0]
    vis.headlight.active = 1
    vis.map.znear, vis.map.zfar = 0.05, 5.0
    spec.stat.extent = 1.0
    spec.stat.center = [0.0, 0.0, 0.0]
    link = spec.add_material(name="selfmodel_link", rgba=list(LINK_RGBA), specular=0.0, shininess=0.0)
    base_rgba = LINK_RGBA if options.mask_base else BASE_RGBA
    base = spec.add_material(name="selfmodel_base", rgba=list(base_rgba), specular=0.0, shininess=0.0,
                             emission=0.0 if options.mask_base else 0.3)
    model = spec.compile()
    static_bodies = {model.body(b).name for b in range(model.nbody) if model.body_weldid[b] == 0}
    for geom in spec.geoms:
        geom.material = (base if geom.parent.name in static_bodies else link).name
        geom.rgba = list(DEFAULT_GEOM_RGBA)
    spec.worldbody.add_camera(name=CAMERA_NAME, pos=[1.0, 0.0, 0.0], xyaxes=[0, 1, 0, 0, 0, 1], fovy=42.0)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    static_geoms = [g for g in range(model.ngeom) if model.body_weldid[model.geom_bodyid[g]] == 0]
    if static_geoms:
        lows = [data.geom_xpos[g][2] - float(model.geom_rbound[g]) for g in static_geoms if model.geom_rbound[g] > 0]
        tops = [_aabb_bottom(model, data, g) for g in static_geoms]
        floor = min(tops) if tops else min(lows)
        spec.worldbody.add_geom(
            name="selfmodel_floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.01], pos=[0, 0, floor],
            group=3, rgba=[1, 1, 1, 0], contype=1, conaffinity=1,
        )
    _add_ee_site(spec, model, options)


def _aabb_bottom(model: mujoco.MjModel, data: mujoco.MjData, g: int) -> float:
    centre, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    corners = data.geom_xpos[g] + (centre + signs * half) @ data.geom_xmat[g].reshape(3, 3).T
    return float(corners[:, 2].min())


def _add_ee_site(spec: mujoco.MjSpec, model: mujoco.MjModel, options: RobotOptions) -> None:
    if options.ee_body is not None:
        body = find_link(spec, options.ee_body, key="data.ee_body")
    elif any(s.name == "ee_tip" for s in spec.sites):
        site = next(s for s in spec.sites if s.name == "ee_tip")
        body = site.parent
        body.add_site(name=EE_SITE, pos=site.pos, group=4)
        return
    else:
        depth = _body_depths(model)
        moving = [b for b in range(1, model.nbody) if model.body_weldid[b] != 0]
        if not moving:
            raise ValueError(f"data.robot={options.path}: no link moves (the robot has no moving joint)")
        body = find_link(spec, model.body(max(moving, key=lambda b: (depth[b], b))).name)
    body.add_site(name=EE_SITE, pos=_tip_in_body(model, body.name), group=4)


def _tip_in_body(model: mujoco.MjModel, body_name: str) -> np.ndarray:
    """Where a ray from the body's origin through the centre of its geometry's bounding box leaves that box
    (the tip of a link that points away from its joint), in the body frame; the origin for a bare frame."""
    b = model.body(body_name).id
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == b and model.geom_group[g] <= 2]
    if not geoms:
        return np.zeros(3)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    corners = []
    for g in geoms:
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[g])
        local = model.geom_aabb[g, :3] + signs * model.geom_aabb[g, 3:]
        corners.append(model.geom_pos[g] + local @ rot.reshape(3, 3).T)
    pts = np.concatenate(corners)
    lo, hi = pts.min(0), pts.max(0)
    d = 0.5 * (lo + hi)
    if np.linalg.norm(d) < 1e-9:
        return np.zeros(3)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d > 0, hi / d, np.where(d < 0, lo / d, np.inf))
    return d * float(np.min(t))


def options_from_config(
    robot: str | None = None,
    variant: str = "intact",
    variant_link: str | None = None,
    joints: Sequence[str] | None = None,
    joint_limits: Sequence | None = None,
    rest: Sequence[float] | None = None,
    mask_base: bool | None = None,
    package_dirs: Sequence[str] = (),
    ee_body: str | None = None,
) -> RobotOptions:
    """:class:`RobotOptions` from config values (lists allowed); ``mask_base`` None: True for a robot file
    (a real arm's base is rarely white), False for the project's arm."""
    if robot is not None and not str(robot).strip():
        robot = None
    return RobotOptions(
        path=None if robot is None else str(robot),
        variant=variant,
        variant_link=variant_link,
        joints=None if joints is None else tuple(joints),
        joint_limits=None if joint_limits is None else tuple(joint_limits),
        rest=None if rest is None else tuple(rest),
        mask_base=(robot is not None) if mask_base is None else bool(mask_base),
        package_dirs=tuple(package_dirs or ()),
        ee_body=ee_body,
    )


@dataclass(frozen=True)
class VirtualFrameCheck:
    """Whether FFKSM's virtual frame fits a robot: joints 0 and 1 of ``q`` a yaw (vertical axis) and a pitch
    (horizontal axis) that meet at the world origin, at rest.

    Attributes:
        ok: the virtual frame applies. axes: (2, 3) world axes of joints 0 and 1 at rest (when ``ok``).
        reason: one line saying what was found.
    """

    ok: bool
    axes: tuple[tuple[float, float, float], tuple[float, float, float]] | None
    reason: str


def check_virtual_frame(model: mujoco.MjModel, joints: JointTable, tol: float = 1e-4) -> VirtualFrameCheck:
    """Check from the kinematics (MuJoCo joint axes and anchors at rest) whether the first two joints of
    ``q`` are a yaw and a pitch through one point at the origin (see :class:`VirtualFrameCheck`)."""
    if len(joints.ids) < 3:
        return VirtualFrameCheck(False, None, f"{len(joints.ids)} joints: the virtual frame needs 3 or more")
    data = mujoco.MjData(model)
    data.qpos[:] = joints.rest_qpos
    mujoco.mj_kinematics(model, data)
    j0, j1 = int(joints.ids[0]), int(joints.ids[1])
    names = joints.names
    hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
    if int(model.jnt_type[j0]) != hinge or int(model.jnt_type[j1]) != hinge:
        return VirtualFrameCheck(False, None, f"joints {names[0]!r}, {names[1]!r} are not both revolute")
    a0, a1 = data.xaxis[j0].copy(), data.xaxis[j1].copy()
    if abs(a0[2]) < 1 - 1e-6:
        return VirtualFrameCheck(False, None, f"joint {names[0]!r} is not a yaw (its axis {np.round(a0, 3).tolist()} "
                                 "is not vertical)")
    if abs(float(a0 @ a1)) > 1e-6:
        return VirtualFrameCheck(False, None, f"joint {names[1]!r} is not a pitch (its axis "
                                 f"{np.round(a1, 3).tolist()} is not horizontal)")
    point = closest_point_of_axes(data.xanchor[j0], a0, data.xanchor[j1], a1, tol)
    if point is None or np.linalg.norm(point) > tol:
        return VirtualFrameCheck(False, None, f"the axes of {names[0]!r} and {names[1]!r} do not meet at the origin")
    # A pitch that is not the file's first child joint still carries the yaw: check that j1 follows j0.
    b0, b = model.jnt_bodyid[j0], model.jnt_bodyid[j1]
    while b not in (0, b0):
        b = model.body_parentid[b]
    if b != b0:
        return VirtualFrameCheck(False, None, f"joint {names[1]!r} is not carried by joint {names[0]!r}")
    axes = (tuple(float(v) for v in a0), tuple(float(v) for v in a1))
    return VirtualFrameCheck(True, axes, f"yaw {names[0]!r} about {np.round(a0, 3).tolist()} and pitch "
                             f"{names[1]!r} about {np.round(a1, 3).tolist()} meet at the origin")


def robot_fingerprint(options: RobotOptions) -> str:
    """A short hash of everything in a robot file that changes its renders (the file, its meshes, the options)."""
    digest = hashlib.sha256(repr(options).encode())
    if not options.is_default_arm:
        text = robot_file_text(options.path, options.package_dirs)
        digest.update(text.encode())
        for path in sorted(set(_asset_paths(text))):
            digest.update(Path(path).read_bytes())
    return digest.hexdigest()[:16]


def _asset_paths(text: str) -> list[str]:
    root = ET.fromstring(text)
    return [el.get(k) for el in root.iter() for k in ("filename", "file") if el.get(k) and os.path.isfile(el.get(k))]
