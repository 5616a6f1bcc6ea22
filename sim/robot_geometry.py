"""Ground-truth geometry of any robot's geoms, meshes included: surface samples, inside tests, reach.

Why: ``sim.geometry`` is exact for the primitive geoms of the project's arm; robots from files are mostly
meshes. Here a mesh is its triangles for surface samples (uniform by area) and its convex hull for inside
tests (as MuJoCo's collisions treat it). Where a robot mixes meshes with primitives, or has meshes at all,
samples are uniform by area on every geom's own surface (faces where two geoms meet inside the body are not
removed; the union sampler of ``sim.geometry`` does that for primitive-only robots).

Example:
    >>> pts = surface_samples(model, data, np.array([3, 4]), 1000, np.random.default_rng(0))  # doctest: +SKIP
"""

from __future__ import annotations

import mujoco
import numpy as np

from sim.geometry import SUPPORTED, sample_surface, sample_union_surface, signed_distance, surface_area

MESH = int(mujoco.mjtGeom.mjGEOM_MESH)


def mesh_triangles(model: mujoco.MjModel, geom: int) -> np.ndarray:
    """(T, 3, 3) float64 triangles of a mesh geom, in the geom's local frame (metres)."""
    mesh = int(model.geom_dataid[geom])
    v0, nv = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
    f0, nf = int(model.mesh_faceadr[mesh]), int(model.mesh_facenum[mesh])
    verts = model.mesh_vert[v0 : v0 + nv].astype(np.float64)
    faces = model.mesh_face[f0 : f0 + nf]
    return verts[faces]


def _triangle_samples(tris: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    pick = rng.choice(len(tris), size=n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tris[pick]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])


def geom_area(model: mujoco.MjModel, geom: int) -> float:
    gtype = int(model.geom_type[geom])
    if gtype == MESH:
        t = mesh_triangles(model, geom)
        return float(0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum())
    return surface_area(gtype, model.geom_size[geom])


def surface_samples(
    model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray, n: int, rng: np.random.Generator
) -> np.ndarray:
    """(n, 3) world points uniform by area on the posed ``geoms`` (ids) of ``model`` at ``data``'s pose."""
    types = model.geom_type[geoms]
    xmat = data.geom_xmat[geoms].reshape(-1, 3, 3)
    if all(int(t) in SUPPORTED for t in types):
        return sample_union_surface(types, model.geom_size[geoms], data.geom_xpos[geoms], xmat, n, rng)
    areas = np.array([geom_area(model, int(g)) for g in geoms])
    which = rng.choice(len(geoms), size=n, p=areas / areas.sum())
    out = np.empty((n, 3))
    for k in np.unique(which):
        g = int(geoms[k])
        sel = which == k
        if int(model.geom_type[g]) == MESH:
            local = _triangle_samples(mesh_triangles(model, g), int(sel.sum()), rng)
        else:
            local = sample_surface(int(model.geom_type[g]), model.geom_size[g], int(sel.sum()), rng)
        out[sel] = data.geom_xpos[g] + local @ xmat[k].T
    return out


class InsideTest:
    """Which world points lie inside posed geoms: exact signed distances for primitives, convex hulls for
    meshes (hulls are built once per mesh)."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self._hulls: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _hull(self, geom: int) -> tuple[np.ndarray, np.ndarray]:
        mesh = int(self.model.geom_dataid[geom])
        if mesh not in self._hulls:
            # imported here: scipy.spatial costs ~0.3 s of every command's start-up, and only mesh geoms need it
            from scipy.spatial import ConvexHull

            v0, nv = int(self.model.mesh_vertadr[mesh]), int(self.model.mesh_vertnum[mesh])
            hull = ConvexHull(self.model.mesh_vert[v0 : v0 + nv].astype(np.float64))
            self._hulls[mesh] = (hull.equations[:, :3], hull.equations[:, 3])
        return self._hulls[mesh]

    def inside(self, data: mujoco.MjData, geoms: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(N,) bool: points (N, 3) inside or on any of ``geoms`` at ``data``'s pose."""
        out = np.zeros(len(points), dtype=bool)
        for g in geoms:
            g = int(g)
            gtype = int(self.model.geom_type[g])
            if gtype != MESH and gtype not in SUPPORTED:
                raise ValueError(f"geom type {gtype} of geom {self.model.geom(g).name!r} has no inside test")
            # Only points in the geom's bounding sphere (MuJoCo's geom_rbound, about the geom's frame) can be
            # inside it: a voxel grid of the workspace then tests a few percent of its points per geom.
            centre, bound = data.geom_xpos[g], float(self.model.geom_rbound[g])
            if bound > 0:
                near = np.flatnonzero(((points - centre) ** 2).sum(1) <= (bound * (1 + 1e-6) + 1e-9) ** 2)
            else:  # no bound known: every point
                near = np.arange(len(points))
            if not len(near):
                continue
            local = (points[near] - centre) @ data.geom_xmat[g].reshape(3, 3)
            if gtype == MESH:
                normals, offsets = self._hull(g)
                out[near] |= np.all(local @ normals.T + offsets <= 1e-9, axis=1)
            else:
                out[near] |= signed_distance(gtype, self.model.geom_size[g], local) <= 0
        return out


def geom_corners_world(model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray) -> np.ndarray:
    """(8 G, 3) world corners of the geoms' local bounding boxes (``geom_aabb``) at ``data``'s pose."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    out = []
    for g in geoms:
        centre, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        out.append(data.geom_xpos[g] + (centre + signs * half) @ data.geom_xmat[g].reshape(3, 3).T)
    return np.concatenate(out) if out else np.zeros((0, 3))
