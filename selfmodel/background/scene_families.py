"""Named scene families: overrides of the scene and sensor ranges that make one hard condition each.

``random`` is the plain ranges of ``conf/background/scene.yaml``. The others are the issue's hard families,
each a few overrides on top of them:

- ``dark``: clutter in the arm's own (dark) colours, a black or banded arm, dark procedural textures;
- ``shadow``: one hard light low from the side, little ambient light;
- ``occluded``: objects in front of the arm covering 10-40 % of it (checked on the render, redrawn if not);
- ``glare``: glossy, reflective arm under bright lights, overexposed;
- ``low_light``: dim lights, strong sensor noise;
- ``motion``: motion blur on every frame;
- ``foliage``: leaves on the walls, green and brown clutter;
- ``lab``: lab benches on the walls, boxes, bottles and cylinders.

Two more families change over a recording (``background.recording_frames``; a single frame of them is a plain
scene): ``distractor`` (a large object moves through the room, behind or in front of the arm) and
``light_change`` (the lights switch to another intensity at one frame).

``textures`` names the procedural texture family (``selfmodel.background.clutter.FAMILIES``) a family's walls use
when the texture bank is procedural.
"""

from __future__ import annotations

SCENE_FAMILIES: dict[str, dict] = {
    "random": {"scene": {}, "sensor": {}},
    "dark": {
        "scene": {"clutter_arm_coloured": 0.8, "clutter_behind": [5, 10], "arm_colours": ["black", "band"]},
        "sensor": {},
        "textures": "dark",
    },
    "shadow": {
        "scene": {"lights": [1, 1], "shadow_lights": 1, "light_elevation_deg": [5.0, 30.0],
                  "light_azimuth_deg": [60.0, 120.0], "light_intensity": [0.8, 1.1], "ambient": [0.02, 0.08]},
        "sensor": {},
    },
    "occluded": {"scene": {"clutter_front": [1, 3]}, "sensor": {}, "coverage": [0.1, 0.4]},
    "glare": {
        "scene": {"arm_specular": [0.7, 1.0], "arm_shininess": [0.7, 1.0], "arm_reflectance": [0.1, 0.3],
                  "light_intensity": [1.0, 1.6], "arm_colours": ["black", "grey", "printed", "band"]},
        "sensor": {"exposure_ev": [0.4, 1.2]},
    },
    "low_light": {
        "scene": {"light_intensity": [0.1, 0.3], "ambient": [0.02, 0.06]},
        "sensor": {"exposure_ev": [-0.5, 0.5], "shot_noise": [0.02, 0.06], "read_noise": [0.001, 0.004]},
    },
    "motion": {"scene": {}, "sensor": {"motion": [0.15, 0.35], "motion_prob": 1.0}},
    "foliage": {"scene": {"clutter_shapes": ["sphere", "ellipsoid", "capsule", "rock"]}, "sensor": {},
                "textures": "foliage"},
    "lab": {"scene": {"clutter_shapes": ["box", "cylinder", "bottle", "ring"]}, "sensor": {}, "textures": "lab"},
    "distractor": {"scene": {"clutter_behind": [2, 6], "clutter_front": [1, 2]}, "sensor": {}},
    "light_change": {"scene": {"lights": [1, 2]}, "sensor": {}},
}
HARD_FAMILIES = ("dark", "shadow", "occluded", "glare", "low_light", "motion", "foliage", "lab")
#: the families that change over a recording
RECORDING_FAMILIES = ("distractor", "light_change")


def check_families(families: str | list[str] | tuple[str, ...]) -> list[str]:
    """The family names of ``families`` (``mixed``: all, ``hard``: the eight hard ones), or ValueError."""
    if isinstance(families, str):
        names = list(SCENE_FAMILIES) if families == "mixed" else list(HARD_FAMILIES) if families == "hard" else [
            families]
    else:
        names = [str(f) for f in families]
    allowed = ", ".join(["mixed", "hard", *SCENE_FAMILIES])
    if not names:
        raise ValueError(f"background.families is empty; allowed: {allowed}")
    for f in names:
        if f not in SCENE_FAMILIES:
            raise ValueError(f"background.families: unknown scene family {f!r}; allowed: {allowed}")
    return names


__all__ = ["HARD_FAMILIES", "RECORDING_FAMILIES", "SCENE_FAMILIES", "check_families"]
