"""What one scene is (``SceneSpec``): plain numbers, drawn by ``sim.scene.sample`` from ``sim.scene.ranges``.

A scene is everything around the robot that a real camera sees and the white-wall render leaves out: textured
backdrop planes, a table, 3-D clutter behind and in front of the arm (some of it in the arm's own colour),
1-3 lights with colour temperature and shadows, the arm's own material, and a small error of the camera's pose
and field of view. ``sample_scene`` draws one concrete :class:`SceneSpec` from a :class:`SceneRanges` and a
numpy Generator; the same generator state always gives the same spec. Nothing here touches MuJoCo: the spec is
plain numbers, which :mod:`sim.scene.render` writes into a compiled model.

Units: metres, degrees for angles in the ranges (radians nowhere here), colours RGB in [0, 1]. The world frame
is the robot's base frame, +z up; the camera looks along ``camera_dir`` (from the camera to the look-at point).
Every range is ``(low, high)`` drawn uniformly; a count range ``(0, 0)`` switches that part off.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np


@dataclass
class Backdrop:
    """A textured plane: centre (3,), unit normal towards the robot (3,), half-side (m), texture crop."""

    centre: np.ndarray
    normal: np.ndarray
    spin: float  # rotation of the texture about the normal, radians
    half_size: float
    texture: int  # index into the texture bank
    crop: tuple[float, float, float]  # (top, left, side) as fractions of the texture's shorter side
    flip: bool
    tint: np.ndarray  # (3,) multiplies the texture


@dataclass
class Clutter:
    """One object: ``shape`` in :data:`CLUTTER_SHAPES`, centre, orientation (w, x, y, z), MuJoCo size (3,),
    colour, and whether it stands between the camera and the robot."""

    shape: str
    pos: np.ndarray
    quat: np.ndarray
    size: np.ndarray
    rgba: np.ndarray
    specular: float
    front: bool
    arm_coloured: bool


@dataclass
class Light:
    """A spot light at ``pos`` aimed along ``dir``; colour = temperature's RGB x intensity."""

    pos: np.ndarray
    dir: np.ndarray
    rgb: np.ndarray
    specular: float
    castshadow: bool


@dataclass
class ArmLook:
    """The robot's materials: ``mode`` in :data:`ARM_COLOURS`; ``band_rgba`` colours one moving part
    (``band_part`` indexes the moving geoms) in mode ``band``; ``base_rgba`` the static parts."""

    mode: str
    rgba: np.ndarray
    band_rgba: np.ndarray
    band_part: int
    base_rgba: np.ndarray
    specular: float
    shininess: float
    reflectance: float


@dataclass
class SceneSpec:
    """One concrete scene. ``None`` / empty parts are off; see :func:`sample_scene`."""

    backdrops: list[Backdrop] = field(default_factory=list)
    table: Backdrop | None = None
    clutter: list[Clutter] = field(default_factory=list)
    lights: list[Light] = field(default_factory=list)
    ambient: float | None = None  # headlight ambient; None: the robot file's headlight
    arm: ArmLook | None = None
    camera_shift: np.ndarray = field(default_factory=lambda: np.zeros(3))
    camera_rotvec: np.ndarray = field(default_factory=lambda: np.zeros(3))  # radians, world frame
    fov_delta_deg: float = 0.0
    empty_rgb: tuple[int, int, int] = (255, 255, 255)  # pixels that show nothing (beyond every backdrop)

    def to_dict(self) -> dict:
        """Plain JSON-friendly numbers (for fingerprints and ``families.csv`` side files)."""
        return _plain(asdict(self))


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return [round(float(v), 6) for v in value.ravel()]
    if isinstance(value, (np.floating, float)):
        return round(float(value), 6)
    if isinstance(value, np.integer):
        return int(value)
    return value


def kelvin_to_rgb(kelvin: float) -> np.ndarray:
    """(3,) RGB in [0, 1] of a black body at ``kelvin`` (1000-40000 K), normalised so the largest is 1.

    Tanner Helland's fit of the CIE 1964 black-body colours; 6600 K is white (1, 1, 1).

    Example:
        >>> kelvin_to_rgb(6600.0).round(2).tolist()
        [1.0, 1.0, 1.0]
    """
    t = min(max(float(kelvin), 1000.0), 40000.0) / 100.0
    r = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
    g = 99.4708025861 * math.log(t) - 161.1195681661 if t <= 66 else 288.1221695283 * (t - 60) ** -0.0755148492
    if t >= 66:
        b = 255.0
    elif t <= 19:
        b = 0.0
    else:
        b = 138.5177312231 * math.log(t - 10) - 305.0447927307
    rgb = np.clip(np.array([r, g, b]) / 255.0, 0.0, 1.0)
    return rgb / rgb.max()


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3,) float64 cross product of two 3-vectors: ``np.cross``'s products and differences in its order (the
    same values), without its general-shape machinery (a tenth of the time on one pair).

    Example:
        >>> cross3(np.array([1.0, 0, 0]), np.array([0, 1.0, 0])).tolist()
        [0.0, 0.0, 1.0]
    """
    a0, a1, a2 = (float(v) for v in a)
    b0, b1, b2 = (float(v) for v in b)
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def hsv(h: float, s: float, v: float) -> np.ndarray:
    i = int(h * 6) % 6
    f = h * 6 - int(h * 6)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    return np.array([(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i])


def arm_colour(mode: str, rng: np.random.Generator) -> np.ndarray:
    """(4,) RGBA of a robot painted in ``mode`` (black, grey, white, printed; band: a dark body)."""
    if mode in ("black", "band"):
        v = rng.uniform(0.02, 0.12)
        return np.array([v, v, v, 1.0])
    if mode == "grey":
        v = rng.uniform(0.25, 0.6)
        return np.array([v, v, v, 1.0])
    if mode == "white":
        v = rng.uniform(0.8, 0.97)
        return np.array([v, v, v, 1.0])
    return np.append(hsv(rng.uniform(), rng.uniform(0.5, 1.0), rng.uniform(0.35, 0.95)), 1.0)


@dataclass(frozen=True)
class SceneFrame:
    """Where the scene is built around: the camera (position, unit view direction, up) and the robot.

    ``arm_points``: (N, 3) points on the robot's moving parts at the frame's pose (clutter keeps clear of
    them); ``floor_z``: the height of the lowest static robot part (the table's top).
    """

    camera_pos: np.ndarray
    look_at: np.ndarray
    up: np.ndarray
    arm_points: np.ndarray
    floor_z: float
    reach: float  # radius (m) around ``look_at`` that the robot may occupy in any pose


__all__ = ["ArmLook", "Backdrop", "Clutter", "Light", "SceneFrame", "SceneSpec", "arm_colour", "cross3", "hsv",
           "kelvin_to_rgb"]
