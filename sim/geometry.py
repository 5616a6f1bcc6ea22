"""Exact geometry of MuJoCo primitive geoms: surface sampling by area, signed distances, reach bounds.

Sizes follow MuJoCo's ``geom_size`` layout: sphere (r), capsule (r, half-length), cylinder (r, half-height),
box (half-x, half-y, half-z). Local frames are the geoms' own (capsule and cylinder axes along local z).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

SPHERE = int(mujoco.mjtGeom.mjGEOM_SPHERE)
CAPSULE = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
CYLINDER = int(mujoco.mjtGeom.mjGEOM_CYLINDER)
BOX = int(mujoco.mjtGeom.mjGEOM_BOX)
SUPPORTED = (SPHERE, CAPSULE, CYLINDER, BOX)

# Points closer than this (metres) to another geom's boundary count as on it.
_ON_SURFACE_TOL = 1e-9
# How far (metres) a sample is pushed along its outward normal to ask whether another geom lies beyond it.
_NUDGE = 1e-6


def _check_type(gtype: int) -> None:
    if gtype not in SUPPORTED:
        raise ValueError(f"geom type {gtype} is not supported; allowed: sphere, capsule, cylinder, box")


def surface_area(gtype: int, size: np.ndarray) -> float:
    """Surface area (m^2) of one geom."""
    _check_type(gtype)
    if gtype == SPHERE:
        return 4 * math.pi * size[0] ** 2
    if gtype == CAPSULE:
        r, h = size[0], size[1]
        return 4 * math.pi * r * h + 4 * math.pi * r**2
    if gtype == CYLINDER:
        r, h = size[0], size[1]
        return 4 * math.pi * r * h + 2 * math.pi * r**2
    sx, sy, sz = size[:3]
    return 8 * (sx * sy + sy * sz + sx * sz)


def _unit_vectors(n: int, rng: np.random.Generator) -> np.ndarray:
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def sample_surface(gtype: int, size: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) points uniform by area on one geom's surface, in its local frame."""
    _check_type(gtype)
    if gtype == SPHERE:
        return _unit_vectors(n, rng) * size[0]
    if gtype in (CAPSULE, CYLINDER):
        r, h = size[0], size[1]
        side = 4 * math.pi * r * h
        ends = surface_area(gtype, size) - side
        on_side = rng.random(n) < side / (side + ends)
        out = np.empty((n, 3))
        k = int(on_side.sum())
        phi = rng.uniform(0, 2 * math.pi, k)
        out[on_side] = np.stack([r * np.cos(phi), r * np.sin(phi), rng.uniform(-h, h, k)], axis=1)
        m = n - k
        if gtype == CAPSULE:
            u = _unit_vectors(m, rng) * r
            u[:, 2] += np.where(u[:, 2] >= 0, h, -h)
        else:
            rad = r * np.sqrt(rng.random(m))
            phi = rng.uniform(0, 2 * math.pi, m)
            z = np.where(rng.random(m) < 0.5, h, -h)
            u = np.stack([rad * np.cos(phi), rad * np.sin(phi), z], axis=1)
        out[~on_side] = u
        return out
    s = np.asarray(size[:3], dtype=np.float64)
    face_area = np.array([s[1] * s[2], s[0] * s[2], s[0] * s[1]])
    axis = rng.choice(3, size=n, p=face_area / face_area.sum())
    out = rng.uniform(-1.0, 1.0, (n, 3)) * s
    sign = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    out[np.arange(n), axis] = sign * s[axis]
    return out


def signed_distance(gtype: int, size: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(N,) signed distance (m, negative inside) of local-frame points (N, 3) to one geom."""
    _check_type(gtype)
    if gtype == SPHERE:
        return np.linalg.norm(p, axis=1) - size[0]
    if gtype == CAPSULE:
        r, h = size[0], size[1]
        axis_pt = np.zeros_like(p)
        axis_pt[:, 2] = np.clip(p[:, 2], -h, h)
        return np.linalg.norm(p - axis_pt, axis=1) - r
    if gtype == CYLINDER:
        r, h = size[0], size[1]
        d = np.stack([np.linalg.norm(p[:, :2], axis=1) - r, np.abs(p[:, 2]) - h], axis=1)
    else:
        d = np.abs(p) - np.asarray(size[:3])
    return np.linalg.norm(np.maximum(d, 0.0), axis=1) + np.minimum(d.max(axis=1), 0.0)


def surface_normal(gtype: int, size: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(N, 3) outward unit normals at local-frame points (N, 3) lying on one geom's surface."""
    _check_type(gtype)
    if gtype == SPHERE:
        n = p.copy()
    elif gtype == CAPSULE:
        n = p.copy()
        n[:, 2] -= np.clip(p[:, 2], -size[1], size[1])
    elif gtype == CYLINDER:
        on_cap = np.abs(p[:, 2]) >= size[1] - _ON_SURFACE_TOL
        n = np.where(on_cap[:, None], [0.0, 0.0, 1.0] * np.sign(p), p * [1.0, 1.0, 0.0])
    else:
        axis = np.argmax(np.abs(p) - np.asarray(size[:3]), axis=1)
        n = np.zeros_like(p)
        n[np.arange(len(p)), axis] = np.sign(p[np.arange(len(p)), axis])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def sample_union_surface(
    types: np.ndarray,
    sizes: np.ndarray,
    xpos: np.ndarray,
    xmat: np.ndarray,
    n: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """(n, 3) world points uniform by area on the outer surface of the union of posed geoms.

    A sample on one geom is rejected (and redrawn) when another geom lies just beyond it along its outward
    normal: that drops parts hidden inside other geoms and faces where two geoms meet inside the union.
    Where two geoms' faces coincide on the outside, only the first geom keeps its samples. The density is
    then uniform on the union's boundary.

    Args:
        types: (G,) MuJoCo geom types; sizes: (G, 3); xpos: (G, 3) world centres; xmat: (G, 3, 3)
            local-to-world rotations; n: number of points; rng: the randomness.
    """
    if len(types) == 0:
        raise ValueError("no geoms to sample a surface from")
    areas = np.array([surface_area(int(t), s) for t, s in zip(types, sizes, strict=True)])
    # Only geoms whose bounding spheres meet can hide or share each other's surface.
    rb = np.array([bounding_radius(int(t), s) for t, s in zip(types, sizes, strict=True)])
    gap = np.linalg.norm(xpos[:, None] - xpos[None], axis=-1) - rb[:, None] - rb[None]
    neighbours = [
        [o for o in range(len(types)) if o != g and gap[g, o] <= 2 * _NUDGE] for g in range(len(types))
    ]
    chunks: list[np.ndarray] = []
    have = 0
    while have < n:
        batch = int((n - have) * 1.6) + 64
        which = rng.choice(len(types), size=batch, p=areas / areas.sum())
        for g in np.unique(which):
            k = int((which == g).sum())
            local = sample_surface(int(types[g]), sizes[g], k, rng)
            world = xpos[g] + local @ xmat[g].T
            pushed = world + _NUDGE * surface_normal(int(types[g]), sizes[g], local) @ xmat[g].T
            keep = np.ones(k, dtype=bool)
            for o in neighbours[g]:
                beyond = signed_distance(int(types[o]), sizes[o], (pushed - xpos[o]) @ xmat[o]) < 0
                d = signed_distance(int(types[o]), sizes[o], (world - xpos[o]) @ xmat[o])
                keep &= ~(beyond | ((np.abs(d) <= _ON_SURFACE_TOL) & (o < g)))
            chunks.append(world[keep])
            have += int(keep.sum())
    pts = np.concatenate(chunks)
    return pts[rng.permutation(len(pts))[:n]]


def bounding_radius(gtype: int, size: np.ndarray) -> float:
    """Radius (m) of the smallest sphere about the geom's centre that holds it."""
    _check_type(gtype)
    if gtype == SPHERE:
        return float(size[0])
    if gtype == CAPSULE:
        return float(size[0] + size[1])
    if gtype == CYLINDER:
        return math.hypot(size[0], size[1])
    return float(np.linalg.norm(size[:3]))


def max_local_extent(gtype: int, size: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> float:
    """Largest distance from the parent body's origin to any point of a geom placed at pos/quat."""
    _check_type(gtype)
    if gtype != BOX:
        return float(np.linalg.norm(pos)) + bounding_radius(gtype, size)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(quat, dtype=np.float64))
    corners = pos + (signs * size[:3]) @ rot.reshape(3, 3).T
    return float(np.linalg.norm(corners, axis=1).max())
