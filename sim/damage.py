"""Damage variants of any robot, as edits of its MuJoCo spec: one link shortened, bent or gone.

The same three edits serve the project's arm (``sim/arm.xml``) and every robot file, applied to the link a
variant names (``data.variant_link``) or, by default, to the chain's distal links:

- ``short_link``: the second-last moving link with geometry (the last when there is one) is shortened by
  :data:`SHORT_LINK_FACTOR` about its origin. Everything it carries moves in along the link, and each of its
  geoms that is elongated along the link (its longest side lies along it) shrinks along that side only, so
  the link keeps its cross-section; other geoms keep their size. On the project's arm: link2 0.10 m -> 0.06 m.
- ``bent_link``: the last moving link bends by :data:`BEND_ANGLE_RAD` about its joint's axis. A link that
  carries other links with geometry turns them about its origin; a distal link of primitive geoms bends at
  its middle: each elongated geom is split into a proximal half that stays and a distal half that turns, and
  everything beyond the middle (sites, other geoms) turns with it; a distal link with meshes (which cannot be
  cut) turns as a whole about its origin. On the project's arm: the end-effector bent by 30 degrees at half
  its length.
- ``no_end_effector``: the last moving link loses its geometry and that of every link it carries; its joints
  stay (``q`` keeps its length; MuJoCo needs a tiny inertia for them) and its sites move to its origin, the
  new tip of the chain.

The link axis is the direction from the link's origin to its one child link, or, for a link with no child
link, to the centre of its geometry.

Example:
    >>> spec = mujoco.MjSpec.from_file("sim/arm.xml")  # doctest: +SKIP
    >>> apply_variant(spec, "short_link")  # doctest: +SKIP
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

VARIANTS: tuple[str, ...] = ("intact", "short_link", "bent_link", "no_end_effector")
SHORT_LINK_FACTOR = 0.6
BEND_ANGLE_RAD = math.radians(30.0)
_ALIGNED = 0.99  # |cos| above which a geom's local axis counts as lying along the link
_ELONGATED = {int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_ELLIPSOID),
              int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER)}


def check_variant(variant: str) -> str:
    """Return ``variant`` if it is known, else raise ValueError listing the allowed names."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown arm variant {variant!r}; allowed: {', '.join(VARIANTS)}")
    return variant


def _mj_rotation(quat) -> Rotation:
    w, x, y, z = np.asarray(quat, dtype=np.float64)
    return Rotation.from_quat([x, y, z, w])


def _mj_quat(rotation: Rotation) -> np.ndarray:
    x, y, z, w = rotation.as_quat()
    return np.array([w, x, y, z])


def _body_depths(model: mujoco.MjModel) -> np.ndarray:
    depth = np.zeros(model.nbody, dtype=int)
    for b in range(1, model.nbody):
        depth[b] = depth[model.body_parentid[b]] + 1
    return depth


def moving_links_with_geometry(spec: mujoco.MjSpec) -> list[str]:
    """The names of the bodies that move and have rendered geometry, proximal first."""
    model = spec.compile()
    depth = _body_depths(model)
    has_geom = np.zeros(model.nbody, dtype=bool)
    has_geom[model.geom_bodyid[model.geom_group <= 2]] = True
    cand = [b for b in range(1, model.nbody) if model.body_weldid[b] != 0 and has_geom[b]]
    cand.sort(key=lambda b: (depth[b], b))
    return [model.body(b).name for b in cand]


def find_link(spec: mujoco.MjSpec, name: str, key: str = "data.variant_link"):
    """The body ``name`` of ``spec``, or a ValueError naming ``key`` and the links there are."""
    body = next((b for b in spec.bodies if b.name == name), None)
    if body is None:
        names = [b.name for b in spec.bodies if b.name and b.name != "world"]
        raise ValueError(f"{key}: no link {name!r} in the robot; it has {', '.join(names)}")
    return body


def _geom_half_extent(geom) -> np.ndarray:
    """Half the size of a primitive geom along its local x, y, z."""
    size = np.asarray(geom.size, dtype=np.float64)
    kind = int(geom.type)
    if kind in (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER)):
        return np.array([size[0], size[0], size[1] + (size[0] if kind == int(mujoco.mjtGeom.mjGEOM_CAPSULE) else 0)])
    return size[:3].copy()


def _resolve_fromto(geom) -> None:
    """Rewrite a geom given by ``fromto`` as the same geom by ``pos``, ``quat`` and ``size`` (the edits move
    and scale those)."""
    fromto = np.asarray(geom.fromto, dtype=np.float64)
    if np.isnan(fromto[0]):
        return
    a, b = fromto[:3], fromto[3:]
    d = b - a
    length = float(np.linalg.norm(d))
    geom.pos = (a + b) / 2
    if length > 1e-12:
        turn, _ = Rotation.align_vectors([d / length], [[0.0, 0.0, 1.0]])
        geom.quat = _mj_quat(turn)
    size = np.asarray(geom.size, dtype=np.float64).copy()
    if int(geom.type) in (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER)):
        size[1] = length / 2
    else:
        size[1] = size[0] if size[1] == 0 else size[1]
        size[2] = length / 2
    geom.size = size
    geom.fromto = [np.nan] * 6


def _link_axis(body) -> np.ndarray | None:
    """The unit direction of the link in its own frame (see the module docstring), or None for a bare point."""
    children = list(body.bodies)
    if len(children) == 1:
        d = np.asarray(children[0].pos, dtype=np.float64)
    else:
        centres = [np.asarray(g.pos, dtype=np.float64) for g in body.geoms]
        d = np.mean(centres, axis=0) if centres else np.zeros(3)
    n = float(np.linalg.norm(d))
    return d / n if n > 1e-9 else None


def _aligned_axis(geom, axis: np.ndarray) -> int | None:
    """The local axis (0, 1, 2) of ``geom`` that lies along ``axis`` (link frame), or None."""
    local = _mj_rotation(geom.quat).inv().apply(axis)
    k = int(np.argmax(np.abs(local)))
    return k if abs(local[k]) > _ALIGNED else None


def _elongated_along(geom, axis: np.ndarray) -> int | None:
    """The local axis of a primitive ``geom`` that lies along ``axis`` when it is the geom's longest side."""
    if int(geom.type) not in _ELONGATED:
        return None
    k = _aligned_axis(geom, axis)
    if k is None:
        return None
    half = _geom_half_extent(geom)
    return k if half[k] >= half.max() - 1e-12 else None


def _scale_along(geom, k: int, factor: float) -> None:
    size = np.asarray(geom.size, dtype=np.float64).copy()
    if int(geom.type) in (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER)):
        size[1] *= factor  # the half-length along local z
    else:
        size[k] *= factor
    geom.size = size


def _shorten(spec: mujoco.MjSpec, body) -> None:
    f = SHORT_LINK_FACTOR
    axis = _link_axis(body)
    for child in body.bodies:
        child.pos = np.asarray(child.pos) * f
    for site in body.sites:
        site.pos = np.asarray(site.pos) * f
    for geom in body.geoms:
        geom.pos = np.asarray(geom.pos) * f
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH:
            mesh = next(m for m in spec.meshes if m.name == geom.meshname)
            scaled = spec.add_mesh(name=f"{mesh.name}_short_{geom.name or id(geom)}", file=mesh.file)
            k = None if axis is None else _aligned_axis(geom, axis)
            scale = np.asarray(mesh.scale, dtype=np.float64) * (f if k is None else 1.0)
            if k is not None:
                scale[k] *= f
            scaled.scale = scale
            scaled.refpos, scaled.refquat = mesh.refpos, mesh.refquat
            geom.meshname = scaled.name
            continue
        k = None if axis is None else _elongated_along(geom, axis)
        if k is not None:
            _scale_along(geom, k, f)
        elif axis is None:
            geom.size = np.asarray(geom.size) * f


def _has_geometry(body) -> bool:
    return bool(body.geoms) or any(_has_geometry(child) for child in body.bodies)


def _bend_axis(body, link_axis: np.ndarray | None) -> np.ndarray:
    joint = next(iter(body.joints), None)
    axis = np.asarray(joint.axis, dtype=np.float64) if joint is not None else np.array([0.0, 1.0, 0.0])
    if np.linalg.norm(axis) < 1e-12:
        axis = np.array([0.0, 1.0, 0.0])
    axis = axis / np.linalg.norm(axis)
    if link_axis is not None and abs(float(axis @ link_axis)) > _ALIGNED:  # a twist would not bend it
        helper = np.array([0.0, 1.0, 0.0]) if abs(link_axis[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        axis = np.cross(link_axis, helper)
        axis /= np.linalg.norm(axis)
    return axis


def _turn(element, turn: Rotation, pivot: np.ndarray) -> None:
    element.pos = pivot + turn.apply(np.asarray(element.pos, dtype=np.float64) - pivot)
    element.quat = _mj_quat(turn * _mj_rotation(element.quat))


def _bend(spec: mujoco.MjSpec, body) -> None:
    link_axis = _link_axis(body)
    turn = Rotation.from_rotvec(_bend_axis(body, link_axis) * BEND_ANGLE_RAD)
    if any(_has_geometry(child) for child in body.bodies):
        for element in [*body.bodies, *body.sites]:
            _turn(element, turn, np.zeros(3))
        return
    reach = 0.0 if link_axis is None else max(_reach_along(g, link_axis) for g in body.geoms)
    straddling = [] if link_axis is None else [g for g in body.geoms if _straddles(g, link_axis, reach / 2)]
    if not straddling or any(int(g.type) == int(mujoco.mjtGeom.mjGEOM_MESH) for g in body.geoms):
        for element in [*body.geoms, *body.sites]:  # nothing to cut (or a mesh): the whole link turns
            _turn(element, turn, np.zeros(3))
        return
    pivot = link_axis * reach / 2  # a distal link bends at half the reach of its geometry along it
    for geom in list(body.geoms):
        if geom in straddling:
            _split_and_bend(body, geom, _elongated_along(geom, link_axis), link_axis, pivot, turn)
        elif float(np.asarray(geom.pos) @ link_axis) > reach / 2:
            _turn(geom, turn, pivot)
    for site in body.sites:
        if float(np.asarray(site.pos) @ link_axis) > reach / 2:
            _turn(site, turn, pivot)


def _reach_along(geom, axis: np.ndarray) -> float:
    """How far along ``axis`` from the link's origin the geom extends."""
    k = _aligned_axis(geom, axis)
    half = _geom_half_extent(geom)
    return float(np.asarray(geom.pos) @ axis) + float(half[k] if k is not None else half.max())


def _straddles(geom, axis: np.ndarray, at: float) -> bool:
    """An elongated primitive geom that the plane across ``axis`` at distance ``at`` cuts."""
    k = _elongated_along(geom, axis)
    if k is None:
        return False
    centre, half = float(np.asarray(geom.pos) @ axis), float(_geom_half_extent(geom)[k])
    return centre - half < at < centre + half


def _split_and_bend(body, geom, k: int, link_axis: np.ndarray, pivot: np.ndarray, turn: Rotation) -> None:
    """Cut ``geom`` at ``pivot`` (across the link) into a proximal part that stays and a distal part that
    turns by ``turn`` about the pivot."""
    pos = np.asarray(geom.pos, dtype=np.float64)
    half = _geom_half_extent(geom)[k]
    start, end = float(pos @ link_axis) - half, float(pos @ link_axis) + half
    cut = float(pivot @ link_axis)
    side = pos - link_axis * float(pos @ link_axis)  # the geom's offset across the link
    distal = body.add_geom()
    for attr in ("type", "size", "quat", "material", "rgba", "group", "contype", "conaffinity", "density",
                 "classname"):
        setattr(distal, attr, getattr(geom, attr))
    if geom.name:
        distal.name = f"{geom.name}_distal"
    proximal_half, distal_half = (cut - start) / 2, (end - cut) / 2
    _scale_along(geom, k, proximal_half / half)
    geom.pos = side + link_axis * (start + proximal_half)
    _scale_along(distal, k, distal_half / half)
    distal.pos = side + link_axis * (cut + distal_half)
    _turn(distal, turn, pivot)


def _remove(spec: mujoco.MjSpec, body) -> None:
    stack = [body]
    while stack:
        b = stack.pop()
        for geom in list(b.geoms):
            spec.delete(geom)
        if b.joints:
            b.mass, b.inertia, b.explicitinertial = 1e-6, [1e-9, 1e-9, 1e-9], True
            b.fullinertia = [np.nan] * 6  # MuJoCo's "unset"
            b.ipos, b.iquat = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]  # an explicit <inertial> in its MJCF too
        stack.extend(b.bodies)
    for site in body.sites:
        site.pos = np.zeros(3)


def apply_variant(spec: mujoco.MjSpec, variant: str, link: str | None = None) -> None:
    """Edit ``spec`` in place into ``variant``, on the body ``link`` (None: the default link, see the module
    docstring)."""
    check_variant(variant)
    if variant == "intact":
        return
    if link is not None:
        body = find_link(spec, link)
    else:
        chain = moving_links_with_geometry(spec)
        if not chain:
            raise ValueError("data.variant: the robot has no moving link with geometry to damage")
        pick = chain[-2] if variant == "short_link" and len(chain) > 1 else chain[-1]
        body = find_link(spec, pick)
    for geom in body.geoms:
        _resolve_fromto(geom)
    {"short_link": _shorten, "bent_link": _bend, "no_end_effector": _remove}[variant](spec, body)
    if spec.modelname:
        spec.modelname = f"{spec.modelname}_{variant}"
