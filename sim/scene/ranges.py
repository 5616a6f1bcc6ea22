"""The documented ranges every scene is drawn from (:class:`SceneRanges`), validated with one clear line.

Units: metres, degrees for angles, colours RGB in [0, 1]. Every range is ``(low, high)`` drawn uniformly;
a count range ``(0, 0)`` switches that part off. ``conf/background/scene.yaml`` lists each key and its range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from selfmodel.base.checks import check_in_range, check_names, check_range_pair, dataclass_settings

ARM_COLOURS = ("black", "grey", "white", "printed", "band")
PRIMITIVES = ("box", "sphere", "cylinder", "capsule", "ellipsoid")
# Procedural meshes (sim.scene.mjcf builds them) and their fixed scale in metres (a mesh cannot be resized
# after compiling).
MESH_SCALE = {"rock": 0.035, "bottle": 0.055, "ring": 0.04}
CLUTTER_SHAPES = (*PRIMITIVES, *MESH_SCALE)
# Most clutter slots of each shape the compiled scene holds (SceneRanges counts are clipped to the total).
MAX_CLUTTER = 12
MAX_BACKDROPS = 3
MAX_LIGHTS = 3
# Where the scene settings sit in a training config (errors name SCENE_KEY.<setting>).
SCENE_KEY = "background.scene"


def _count(name: str, value: object, high: int) -> tuple[int, int]:
    a, b = check_range_pair(name, value, 0, high)
    if a != int(a) or b != int(b):
        raise ValueError(f"{name} = {list(value)} must be integers")  # type: ignore[arg-type]
    return int(a), int(b)


@dataclass(frozen=True)
class SceneRanges:
    """The documented ranges every scene is drawn from (``conf/background/scene.yaml`` lists them).

    Counts are ``(low, high)`` integers (``(0, 0)``: off), other ranges ``(low, high)`` uniform.
    ``arm_colours`` empty leaves the robot file's own materials; ``lights = (0, 0)`` keeps the robot file's
    headlight alone (the white-wall lighting); the camera jitter values are standard deviations.
    """

    backdrops: tuple[int, int] = (1, 3)
    backdrop_distance: tuple[float, float] = (0.35, 0.9)  # m behind the robot's root (along the view)
    backdrop_tilt_deg: tuple[float, float] = (0.0, 30.0)
    backdrop_size: tuple[float, float] = (0.4, 1.2)  # half-side, m
    table: bool = True
    table_drop: tuple[float, float] = (0.0, 0.0)  # m below the lowest static part of the robot
    clutter_behind: tuple[int, int] = (2, 7)
    clutter_front: tuple[int, int] = (0, 2)
    clutter_size: tuple[float, float] = (0.015, 0.06)  # m, half-size of a primitive
    clutter_shapes: tuple[str, ...] = CLUTTER_SHAPES
    clutter_arm_coloured: float = 0.3  # share of clutter in the arm's colour (the paper's black pigeons)
    front_distance: tuple[float, float] = (0.35, 0.7)  # m from the camera, for clutter in front
    lights: tuple[int, int] = (1, 3)
    light_temperature_k: tuple[float, float] = (2700.0, 7500.0)
    light_intensity: tuple[float, float] = (0.35, 0.9)
    light_elevation_deg: tuple[float, float] = (15.0, 80.0)
    light_azimuth_deg: tuple[float, float] = (-150.0, 150.0)  # 0: from the camera's side
    ambient: tuple[float, float] = (0.05, 0.3)  # headlight ambient while scene lights are on
    shadows: bool = True
    shadow_lights: int = 1  # how many of the lights cast shadows (each costs a shadow-map pass)
    arm_colours: tuple[str, ...] = ARM_COLOURS
    arm_specular: tuple[float, float] = (0.0, 0.6)
    arm_shininess: tuple[float, float] = (0.0, 0.8)
    arm_reflectance: tuple[float, float] = (0.0, 0.15)
    camera_shift_m: float = 0.003  # standard deviation per axis
    camera_rotation_deg: float = 0.3  # standard deviation of the rotation angle
    fov_jitter_deg: float = 0.5  # standard deviation of the vertical field of view
    textures: int = 1  # how many textures the bank holds must be >= this (checked by the renderer)

    @classmethod
    def from_config(cls, values: dict | None, key: str = SCENE_KEY) -> SceneRanges:
        """Build from a config mapping with every key optional; unknown keys fail naming the allowed ones.
        ``key`` is where the mapping sits in the user's config (errors name ``key.<setting>``)."""
        return cls(**dataclass_settings(cls, values, key, "a scene setting")).checked(key)

    def checked(self, key: str = SCENE_KEY) -> SceneRanges:
        """Validated copy with tuples (ValueError naming ``key.<setting>`` on a bad value)."""
        out: dict = {}
        for f in fields(self):
            v = getattr(self, f.name)
            name = f"{key}.{f.name}"
            if f.name in ("backdrops",):
                out[f.name] = _count(name, v, MAX_BACKDROPS)
            elif f.name in ("clutter_behind", "clutter_front"):
                out[f.name] = _count(name, v, MAX_CLUTTER)
            elif f.name == "lights":
                out[f.name] = _count(name, v, MAX_LIGHTS)
            elif f.name == "arm_colours":
                out[f.name] = check_names(name, v, ARM_COLOURS)
            elif f.name == "clutter_shapes":
                out[f.name] = check_names(name, v, CLUTTER_SHAPES)
                if not out[f.name]:
                    raise ValueError(f"{name} needs at least one shape; allowed: {', '.join(CLUTTER_SHAPES)}")
            elif f.name in ("table", "shadows"):
                if not isinstance(v, bool):
                    raise ValueError(f"{name} must be true or false, got {v!r}")
                out[f.name] = v
            elif f.name in ("clutter_arm_coloured",):
                out[f.name] = check_in_range(name, v, 0.0, 1.0)
            elif f.name in ("camera_shift_m", "camera_rotation_deg", "fov_jitter_deg"):
                out[f.name] = check_in_range(name, v, 0.0, 10.0)
            elif f.name in ("textures", "shadow_lights"):
                n = check_in_range(name, v, 0, MAX_LIGHTS * 1000)
                if not n.is_integer():
                    raise ValueError(f"{name} must be a non-negative integer, got {v!r}")
                out[f.name] = int(n)
            else:
                lo = 0.0 if not f.name.endswith(("azimuth_deg",)) else -360.0
                hi = {"backdrop_tilt_deg": 80.0, "light_elevation_deg": 90.0, "light_azimuth_deg": 360.0,
                      "arm_specular": 1.0, "arm_shininess": 1.0, "arm_reflectance": 1.0, "ambient": 1.0,
                      "light_intensity": 3.0, "light_temperature_k": 20000.0}.get(f.name, math.inf)
                out[f.name] = check_range_pair(name, v, lo, hi)
        if out["clutter_behind"][1] + out["clutter_front"][1] > MAX_CLUTTER:
            raise ValueError(f"{key}.clutter_behind + clutter_front may hold at most {MAX_CLUTTER} objects")
        if out["light_temperature_k"][0] < 1000.0:
            raise ValueError(f"{key}.light_temperature_k must be >= 1000 K")
        return replace(self, **out)

    @classmethod
    def off(cls) -> SceneRanges:
        """Every scene part switched off: the robot file's own render (white wall, headlight, no jitter)."""
        return cls(backdrops=(0, 0), table=False, clutter_behind=(0, 0), clutter_front=(0, 0), lights=(0, 0),
                   arm_colours=(), camera_shift_m=0.0, camera_rotation_deg=0.0, fov_jitter_deg=0.0,
                   shadows=False)


__all__ = ["ARM_COLOURS", "CLUTTER_SHAPES", "MAX_BACKDROPS", "MAX_CLUTTER", "MAX_LIGHTS", "MESH_SCALE",
           "PRIMITIVES", "SCENE_KEY", "SceneRanges"]
