"""The seeded draw of one scene: :func:`sample_scene` turns ranges and a numpy Generator into a SceneSpec.

The same generator state always gives the same spec. Clutter keeps clear of the robot's points at the frame's
pose; objects "in front" are placed on lines of sight from the camera to the robot, so they may cover part of
it; lights are placed on a sphere around the robot, aimed at it.
"""

from __future__ import annotations

import math

import numpy as np

from sim.scene.ranges import MESH_SCALE, PRIMITIVES, SceneRanges
from sim.scene.spec import (
    ArmLook,
    Backdrop,
    Clutter,
    Light,
    SceneFrame,
    SceneSpec,
    arm_colour,
    cross3,
    hsv,
    kelvin_to_rgb,
)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _random_quat(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def _backdrop(rng: np.random.Generator, r: SceneRanges, frame: SceneFrame, n_textures: int) -> Backdrop:
    view = _unit(frame.look_at - frame.camera_pos)
    up = _unit(frame.up - view * float(frame.up @ view))
    side = cross3(view, up)
    depth = frame.reach + rng.uniform(*r.backdrop_distance)
    centre = frame.look_at + view * depth + side * rng.uniform(-0.3, 0.3) + up * rng.uniform(-0.15, 0.25)
    tilt = math.radians(rng.uniform(*r.backdrop_tilt_deg))
    heading = rng.uniform(0, 2 * math.pi)
    axis = math.cos(heading) * side + math.sin(heading) * up
    normal = -view * math.cos(tilt) + axis * math.sin(tilt)
    top, left = rng.uniform(0, 0.4, size=2)
    return Backdrop(
        centre=centre, normal=_unit(normal), spin=rng.uniform(-0.2, 0.2),
        half_size=rng.uniform(*r.backdrop_size), texture=int(rng.integers(n_textures)),
        crop=(float(top), float(left), float(rng.uniform(0.45, 1.0 - max(top, left)))),
        flip=bool(rng.integers(2)), tint=rng.uniform(0.75, 1.0, size=3),
    )


def _clear_of_arm(pos: np.ndarray, radius: float, frame: SceneFrame, margin: float = 0.01) -> bool:
    if len(frame.arm_points) == 0:
        return True
    return float(np.min(np.linalg.norm(frame.arm_points - pos, axis=1))) > radius + margin


def _clutter_shape(rng: np.random.Generator, r: SceneRanges) -> tuple[str, np.ndarray]:
    shape = r.clutter_shapes[int(rng.integers(len(r.clutter_shapes)))]
    s = rng.uniform(*r.clutter_size, size=3)
    if shape in ("sphere",):
        s[1:] = s[0]
    elif shape in ("cylinder", "capsule"):
        s[1] = s[2] = 0.0
        s[1] = rng.uniform(r.clutter_size[0], 2.5 * r.clutter_size[1])  # half-length
    elif shape in MESH_SCALE:
        s[:] = MESH_SCALE[shape]
    return shape, s


def _extent(shape: str, size: np.ndarray) -> float:
    if shape in ("cylinder", "capsule"):
        return float(size[0] + size[1])
    return float(np.max(size[:3]) * (1.8 if shape == "box" else 1.1))


def _clutter(
    rng: np.random.Generator, r: SceneRanges, frame: SceneFrame, front: bool, arm_rgba: np.ndarray | None
) -> Clutter | None:
    view = _unit(frame.look_at - frame.camera_pos)
    up = _unit(frame.up - view * float(frame.up @ view))
    side = cross3(view, up)
    for _ in range(20):
        shape, size = _clutter_shape(rng, r)
        if front and shape in PRIMITIVES:
            size = size * 0.5  # near the camera: a small object covers as much as a big one further away
        ext = _extent(shape, size)
        if front:
            # On the line of sight to a random arm point, a little off it: it may cover part of the robot.
            target = (frame.arm_points[int(rng.integers(len(frame.arm_points)))]
                      if len(frame.arm_points) else frame.look_at)
            ray = _unit(target - frame.camera_pos)
            pos = frame.camera_pos + ray * rng.uniform(*r.front_distance)
            pos = pos + (side * rng.normal(0, 0.02) + up * rng.normal(0, 0.02))
        else:
            depth = rng.uniform(-0.6, 1.0) * frame.reach
            lateral = rng.uniform(-1.6, 1.6) * frame.reach
            pos = frame.look_at + view * depth + side * lateral
            pos[2] = frame.floor_z + ext * rng.uniform(0.5, 1.0) + (
                rng.uniform(0, 0.35) if rng.uniform() < 0.35 else 0.0)
        if not _clear_of_arm(pos, ext, frame):
            continue
        coloured = arm_rgba is not None and rng.uniform() < r.clutter_arm_coloured
        if coloured:
            rgba = arm_rgba.copy()
            rgba[:3] = np.clip(rgba[:3] * rng.uniform(0.85, 1.15), 0, 1)
        else:
            rgba = np.append(hsv(rng.uniform(), rng.uniform(0, 1), rng.uniform(0.05, 1.0)), 1.0)
        return Clutter(shape=shape, pos=pos, quat=_random_quat(rng), size=size, rgba=rgba,
                       specular=float(rng.uniform(0, 0.6)), front=front, arm_coloured=bool(coloured))
    return None


def _light(rng: np.random.Generator, r: SceneRanges, frame: SceneFrame, castshadow: bool) -> Light:
    view = _unit(frame.look_at - frame.camera_pos)
    flat = _unit(np.array([view[0], view[1], 0.0])) if abs(view[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    az = math.radians(rng.uniform(*r.light_azimuth_deg))
    el = math.radians(rng.uniform(*r.light_elevation_deg))
    toward_camera = -flat
    horiz = cross3(np.array([0.0, 0.0, 1.0]), toward_camera)
    d = (math.cos(el) * (math.cos(az) * toward_camera + math.sin(az) * horiz) + math.sin(el) * np.array([0, 0, 1.0]))
    pos = frame.look_at + d * rng.uniform(1.2, 2.0)
    aim = frame.look_at + rng.normal(0, 0.05, size=3)
    rgb = kelvin_to_rgb(rng.uniform(*r.light_temperature_k)) * rng.uniform(*r.light_intensity)
    return Light(pos=pos, dir=_unit(aim - pos), rgb=rgb, specular=float(rng.uniform(0.1, 0.5)),
                 castshadow=castshadow)


def sample_camera(rng: np.random.Generator, ranges: SceneRanges) -> tuple[np.ndarray, np.ndarray, float]:
    """The camera's jitter around its configured pose: a shift (3,) in m (``camera_shift_m`` per axis), a rotation
    vector (3,) in radians about a random axis (``camera_rotation_deg``) and a change of the vertical field of
    view in degrees (``fov_jitter_deg``), each normal with those standard deviations (zero: no jitter).

    Example:
        >>> shift, rotvec, fov = sample_camera(np.random.default_rng(0), SceneRanges(camera_shift_m=0.0,
        ...     camera_rotation_deg=0.0, fov_jitter_deg=0.0))
        >>> float(abs(shift).max() + abs(rotvec).max() + abs(fov))
        0.0
    """
    shift = rng.normal(0, ranges.camera_shift_m, size=3)
    axis = _unit(rng.normal(size=3))
    rotvec = axis * math.radians(rng.normal(0, ranges.camera_rotation_deg))
    return shift, rotvec, float(rng.normal(0, ranges.fov_jitter_deg))


def sample_scene(
    rng: np.random.Generator, ranges: SceneRanges, frame: SceneFrame, n_textures: int, n_moving_parts: int
) -> SceneSpec:
    """Draw one :class:`SceneSpec` (same generator state, same spec).

    Args:
        rng: the sample's numpy Generator (it advances).
        ranges: what to draw from (:class:`SceneRanges`, validated).
        frame: the camera and the robot at this sample's pose (:class:`SceneFrame`).
        n_textures: size of the texture bank backdrops and the table index into (>= 1 when they are on).
        n_moving_parts: how many moving geoms the robot has (the coloured band picks one).
    """
    r = ranges
    spec = SceneSpec()
    if r.arm_colours:
        mode = r.arm_colours[int(rng.integers(len(r.arm_colours)))]
        base_v = rng.uniform(0.6, 0.97) if rng.uniform() < 0.6 else rng.uniform(0.05, 0.6)
        spec.arm = ArmLook(
            mode=mode, rgba=arm_colour(mode, rng),
            band_rgba=np.append(hsv(rng.uniform(), rng.uniform(0.6, 1.0), rng.uniform(0.5, 1.0)), 1.0),
            band_part=int(rng.integers(max(n_moving_parts, 1))),
            base_rgba=np.array([base_v, base_v, base_v, 1.0]),
            specular=float(rng.uniform(*r.arm_specular)), shininess=float(rng.uniform(*r.arm_shininess)),
            reflectance=float(rng.uniform(*r.arm_reflectance)),
        )
    textured = r.backdrops[1] > 0 or r.table
    if textured and n_textures < 1:
        raise ValueError("background: backdrops and the table need at least one texture (background.textures)")
    for _ in range(int(rng.integers(r.backdrops[0], r.backdrops[1] + 1))):
        spec.backdrops.append(_backdrop(rng, r, frame, n_textures))
    if r.table:
        z = frame.floor_z - rng.uniform(*r.table_drop)
        top, left = rng.uniform(0, 0.4, size=2)
        spec.table = Backdrop(
            centre=np.array([frame.look_at[0], frame.look_at[1], z]), normal=np.array([0.0, 0.0, 1.0]),
            spin=rng.uniform(0, 2 * math.pi), half_size=3.0, texture=int(rng.integers(n_textures)),
            crop=(float(top), float(left), float(rng.uniform(0.3, 0.6))), flip=bool(rng.integers(2)),
            tint=rng.uniform(0.6, 1.0, size=3),
        )
    arm_rgba = spec.arm.rgba if spec.arm is not None else np.array([0.06, 0.06, 0.06, 1.0])
    for front, (lo, hi) in ((False, r.clutter_behind), (True, r.clutter_front)):
        for _ in range(int(rng.integers(lo, hi + 1))):
            c = _clutter(rng, r, frame, front, arm_rgba)
            if c is not None:
                spec.clutter.append(c)
    n_lights = int(rng.integers(r.lights[0], r.lights[1] + 1))
    for k in range(n_lights):
        spec.lights.append(_light(rng, r, frame, castshadow=r.shadows and k < r.shadow_lights))
    if n_lights:
        spec.ambient = float(rng.uniform(*r.ambient))
    spec.camera_shift, spec.camera_rotvec, spec.fov_delta_deg = sample_camera(rng, r)
    if spec.backdrops or spec.table is not None:
        v = rng.uniform(0.3, 0.95)
        spec.empty_rgb = tuple(int(round(255 * c)) for c in np.clip(v * rng.uniform(0.85, 1.0, 3), 0, 1))
    return spec


__all__ = ["sample_camera", "sample_scene"]
