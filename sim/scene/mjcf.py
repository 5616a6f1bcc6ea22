"""The scene around a robot as MJCF: one compiled skeleton with named slots that every sample re-dresses.

Recompiling XML per frame costs more than rendering it, so :func:`scene_xml` adds to the robot's MJCF, once,
a fixed set of named parts in ``<default>`` classes, and :mod:`sim.scene.render` writes each sample's
:class:`sim.scene.spec.SceneSpec` into the compiled model's arrays (positions, sizes, colours, materials,
light parameters, texture pixels):

- ``scene_backdrop_K`` (class ``scene_backdrop``): textured planes, each with its own texture and material;
- ``scene_table`` (class ``scene_table``): the table or floor plane, textured;
- ``scene_sky``: a far wall in a plain colour behind everything, whenever the scene has planes;
- ``scene_<shape>_K`` (class ``scene_clutter``): clutter slots of every primitive shape, and of three small
  procedural meshes (a rock, a bottle, a ring), each with its own material;
- ``scene_light_K`` (class ``scene_light``): spot lights;
- materials ``scene_arm``, ``scene_band`` and ``scene_base`` that the robot's geoms are switched to.

Slots not used by a sample sit in geom group :data:`HIDDEN_GROUP`, which is never drawn. Every scene part is
static (a geom of a body welded to the world, after the robot's, nearest parts first: see :func:`scene_xml`)
and collides with nothing, so it never enters the robot mask or a collision check.
The robot comes in as MJCF text (e.g. ``sim.robot.robot_xml``): any robot file works, and its camera
``main`` (added if missing) is the one rendered.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np

from sim.scene.ranges import MAX_BACKDROPS, MAX_CLUTTER, MAX_LIGHTS, MESH_SCALE, PRIMITIVES

VISIBLE_GROUP = 2
HIDDEN_GROUP = 5
MESHES = tuple(MESH_SCALE)


def _fmt(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in np.ravel(values))


def _rock() -> tuple[np.ndarray, np.ndarray]:
    """A lumpy stone: an icosahedron subdivided once, radii perturbed from a fixed seed (unit size)."""
    t = (1 + math.sqrt(5)) / 2
    v = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
         [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11],
         [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    verts = [np.array(p, float) / np.linalg.norm(p) for p in v]
    mid: dict[tuple[int, int], int] = {}

    def middle(a: int, b: int) -> int:
        key = (min(a, b), max(a, b))
        if key not in mid:
            p = verts[a] + verts[b]
            verts.append(p / np.linalg.norm(p))
            mid[key] = len(verts) - 1
        return mid[key]

    faces = []
    for a, b, c in f:
        ab, bc, ca = middle(a, b), middle(b, c), middle(c, a)
        faces += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
    rng = np.random.default_rng(7)
    pts = np.stack(verts) * rng.uniform(0.75, 1.1, size=(len(verts), 1)) * np.array([1.0, 0.8, 0.6])
    return pts, np.array(faces)


def _lathe(profile: list[tuple[float, float]], n: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """A surface of revolution about z through (radius, z) profile points, closed at both ends."""
    pts, faces = [], []
    for r, z in profile:
        for k in range(n):
            a = 2 * math.pi * k / n
            pts.append([r * math.cos(a), r * math.sin(a), z])
    rings = len(profile)
    for i in range(rings - 1):
        for k in range(n):
            a, b = i * n + k, i * n + (k + 1) % n
            c, d = a + n, b + n
            faces += [[a, b, d], [a, d, c]]
    bottom, top = len(pts), len(pts) + 1
    pts += [[0, 0, profile[0][1]], [0, 0, profile[-1][1]]]
    for k in range(n):
        faces.append([bottom, (k + 1) % n, k])
        last = (rings - 1) * n
        faces.append([top, last + k, last + (k + 1) % n])
    return np.array(pts, float), np.array(faces)


def _ring(n: int = 20, m: int = 8, big: float = 0.7, small: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """A torus (a tape roll, a cup's rim): not convex, so its hole shows the scene behind it."""
    pts, faces = [], []
    for i in range(n):
        a = 2 * math.pi * i / n
        for j in range(m):
            b = 2 * math.pi * j / m
            rr = big + small * math.cos(b)
            pts.append([rr * math.cos(a), rr * math.sin(a), small * math.sin(b)])
    for i in range(n):
        for j in range(m):
            a, b = i * m + j, i * m + (j + 1) % m
            c, d = ((i + 1) % n) * m + j, ((i + 1) % n) * m + (j + 1) % m
            faces += [[a, c, d], [a, d, b]]
    return np.array(pts, float), np.array(faces)


def mesh_shapes() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The procedural meshes (vertices (V, 3) of about unit size, faces (F, 3)) the scene can place."""
    bottle = [(0.45, -1.0), (0.5, -0.9), (0.5, 0.2), (0.3, 0.5), (0.18, 0.7), (0.18, 1.0)]
    return {"rock": _rock(), "bottle": _lathe(bottle), "ring": _ring()}


def slot_names() -> dict[str, list[str]]:
    """Geom names of every clutter slot, by shape: ``scene_<shape>_K``, K < MAX_CLUTTER."""
    return {s: [f"scene_{s}_{k}" for k in range(MAX_CLUTTER)] for s in (*PRIMITIVES, *MESHES)}


def _sub(parent: ET.Element, tag: str, **attrs) -> ET.Element:
    return ET.SubElement(parent, tag, {k: str(v) for k, v in attrs.items()})


def scene_xml(robot_xml: str, texture_size: int = 256, shadow_size: int = 512, width: int = 640,
              height: int = 480) -> str:
    """The robot's MJCF with every scene slot added (see the module docstring).

    Args:
        robot_xml: MJCF text of the robot (its moving parts are the bodies not welded to the world).
        texture_size: side in pixels of each backdrop's and the table's texture.
        shadow_size: shadow-map side in pixels (0: no shadows can be drawn).
        width, height: the largest image the renderer may draw (the offscreen buffer).
    """
    root = ET.fromstring(robot_xml)
    if root.tag != "mujoco":
        raise ValueError("scene_xml needs MJCF text whose root element is <mujoco>")
    visual = root.find("visual")
    if visual is None:
        visual = _sub(root, "visual")
    quality = visual.find("quality")
    if quality is None:
        quality = _sub(visual, "quality")
    quality.set("shadowsize", str(int(shadow_size)))
    quality.set("offsamples", "0")
    glob = visual.find("global")
    if glob is None:
        glob = _sub(visual, "global")
    glob.set("offwidth", str(max(int(width), int(glob.get("offwidth", 0)))))
    glob.set("offheight", str(max(int(height), int(glob.get("offheight", 0)))))

    asset = root.find("asset")
    if asset is None:
        asset = _sub(root, "asset")
    defaults = root.find("default")
    if defaults is None:
        defaults = ET.Element("default")
        root.insert(0, defaults)
    geom_common = {"contype": 0, "conaffinity": 0, "group": HIDDEN_GROUP, "mass": 0}
    for cls, extra in (("scene_backdrop", {"type": "plane"}), ("scene_table", {"type": "plane"}),
                       ("scene_clutter", {})):
        d = _sub(defaults, "default", **{"class": cls})
        _sub(d, "geom", **geom_common, **extra)
    d = _sub(defaults, "default", **{"class": "scene_light"})
    _sub(d, "light", type="spot", active="false", castshadow="false", cutoff=70, exponent=2,
         attenuation="1 0 0", diffuse="0 0 0", specular="0 0 0", ambient="0 0 0")

    for name in ("scene_arm", "scene_band", "scene_base"):
        _sub(asset, "material", name=name, rgba="0.06 0.06 0.06 1", specular=0, shininess=0, reflectance=0)
    planes = [f"scene_backdrop_{k}" for k in range(MAX_BACKDROPS)] + ["scene_table"]
    for name in planes:
        _sub(asset, "texture", name=f"{name}_tex", type="2d", builtin="flat", rgb1="0.5 0.5 0.5",
             width=texture_size, height=texture_size)
        _sub(asset, "material", name=f"{name}_mat", texture=f"{name}_tex", texrepeat="1 1",
             texuniform="false", specular="0.05", shininess="0.1")
    for mesh, (v, f) in mesh_shapes().items():
        _sub(asset, "mesh", name=f"scene_mesh_{mesh}", vertex=_fmt(v), scale=_fmt([MESH_SCALE[mesh]] * 3),
             face=" ".join(str(int(i)) for i in f.ravel()))
    slots = slot_names()
    for names in slots.values():
        for name in names:
            _sub(asset, "material", name=f"{name}_mat", rgba="0.5 0.5 0.5 1", specular="0.2", shininess="0.3")

    world = root.find("worldbody")
    if world is None:
        raise ValueError("scene_xml: the robot MJCF has no <worldbody>")
    if root.find(".//camera[@name='main']") is None:
        _sub(world, "camera", name="main", pos="1 0 0", xyaxes="0 1 0 0 0 1", fovy="42")
    _sub(asset, "material", name="scene_sky_mat", rgba="1 1 1 1", specular="0", shininess="0",
         emission="0.6")
    # Every scene part is a geom of one static body after the robot's bodies, nearest first: clutter, the
    # table, the backdrops, the far wall. MuJoCo draws opaque geoms in geom order, so the robot and the
    # clutter fill the depth buffer before the planes behind them, whose hidden fragments then fail the depth
    # test before they are shaded (the same image: the nearest fragment wins in any order).
    planes_xml = [{"name": "scene_sky", "material": "scene_sky_mat", "size": "20 20 5", "class": "scene_backdrop"}]
    planes_xml += [{"name": name, "material": f"{name}_mat", "size": "1 1 0.1",
                    "class": "scene_table" if name == "scene_table" else "scene_backdrop"} for name in planes]
    clutter_xml = [{"name": name, "type": shape, "size": "0.02 0.02 0.02", "material": f"{name}_mat",
                    "class": "scene_clutter"} for shape in PRIMITIVES for name in slots[shape]]
    clutter_xml += [{"name": name, "type": "mesh", "mesh": f"scene_mesh_{mesh}", "material": f"{name}_mat",
                     "class": "scene_clutter"} for mesh in MESHES for name in slots[mesh]]
    holder, parts = _sub(world, "body", name="scene_parts"), clutter_xml + planes_xml[::-1]
    for attrs in parts:
        _sub(holder, "geom", pos="0 0 -10", **attrs)
    for k in range(MAX_LIGHTS):
        _sub(world, "light", name=f"scene_light_{k}", pos="0 0 2", dir="0 0 -1", **{"class": "scene_light"})
    return ET.tostring(root, encoding="unicode")


__all__ = ["HIDDEN_GROUP", "MESHES", "VISIBLE_GROUP", "mesh_shapes", "scene_xml",
           "slot_names"]
