"""The scene renderer on known answers: visible masks, effects off, seeds, ranges."""

from __future__ import annotations

import numpy as np
import pytest

from sim.arm import ArmSimulator
from sim.robot import robot_xml
from sim.scene import SceneRanges, SceneRenderer, SceneSpec, kelvin_to_rgb, sample_scene
from sim.scene.spec import Clutter

Q0 = np.zeros(4)


def _box(pos, size) -> Clutter:
    return Clutter(shape="box", pos=np.asarray(pos, float), quat=np.array([1.0, 0, 0, 0]),
                   size=np.asarray(size, float), rgba=np.array([0.1, 0.1, 0.1, 1.0]), specular=0.0, front=True,
                   arm_coloured=True)


def test_visible_mask_is_the_segmentation_render_without_an_occluder(arm32):
    arm64 = ArmSimulator(resolution=64)
    r = SceneRenderer(robot_xml(), arm64.camera, 64, 64, [], mask_size=64)
    out = r.render(Q0, SceneSpec())
    truth = arm64.render(Q0).robot_mask
    assert truth.sum() > 50
    assert np.array_equal(out.robot, truth)
    assert np.array_equal(r.robot_only_mask(), truth)
    r.close()
    arm64.close()


def test_an_occluder_in_front_removes_exactly_the_pixels_it_covers(renderer):
    alone = renderer.render(Q0, SceneSpec())
    occluder = _box([0.5, 0.0, 0.1], [0.005, 0.03, 0.012])  # halfway to the camera, across the upper links
    out = renderer.render(Q0, SceneSpec(clutter=[occluder]))
    full = renderer.robot_only_mask()
    assert np.array_equal(full, alone.robot)  # hiding the scene gives back the unoccluded robot
    box_id = renderer._slots["box"][0]
    covered = out.geom_id == box_id
    assert (covered & full).sum() > 10  # it does stand in front of the arm
    assert np.array_equal(out.robot, full & ~covered)  # visible = segmentation render minus what it covers
    assert not (out.robot & covered).any()


def test_the_segmentation_pass_alone_gives_the_render_s_visible_mask(renderer):
    occluder = _box([0.5, 0.0, 0.1], [0.005, 0.03, 0.012])
    for spec in (SceneSpec(), SceneSpec(clutter=[occluder])):
        visible = renderer.visible_robot(Q0, spec)
        assert np.array_equal(visible, renderer.render(Q0, spec).robot)
    assert visible.sum() < renderer.robot_only_mask().sum()  # the occluder covers part of it


def test_an_occluder_behind_the_arm_changes_nothing(renderer):
    alone = renderer.render(Q0, SceneSpec())
    behind = renderer.render(Q0, SceneSpec(clutter=[_box([-0.3, 0.0, 0.1], [0.02, 0.2, 0.2])]))
    assert np.array_equal(alone.robot, behind.robot)


def test_every_effect_off_is_the_white_wall_render(arm32):
    r = SceneRenderer(robot_xml(), arm32.camera, 32, 32, [], mask_size=32)
    rng = np.random.default_rng(0)
    for q in arm32.sample_valid_poses(4, 5):
        frame = r.scene_frame(arm32.surface_points(q, 50, 0), 0.27)
        spec = sample_scene(rng, SceneRanges.off().checked(), frame, 0, len(r.moving_parts))
        out = r.render(q.astype(np.float64), spec)
        ref = arm32.render(q)
        assert np.array_equal(out.rgb, ref.rgb)
        assert np.array_equal(out.robot, ref.robot_mask)
    r.close()


def _spec_for(renderer, arm32, seed: int) -> SceneSpec:
    frame = renderer.scene_frame(arm32.surface_points(Q0, 64, 0), 0.27)
    return sample_scene(np.random.default_rng(seed), SceneRanges().checked(), frame, 3, len(renderer.moving_parts))


def test_same_seed_same_scene_and_image(renderer, arm32):
    a, b, c = (_spec_for(renderer, arm32, s) for s in (4, 4, 5))
    assert a.to_dict() == b.to_dict()
    assert a.to_dict() != c.to_dict()
    ia = renderer.render(Q0, a).rgb
    renderer.render(Q0, c)  # another scene in between: nothing of it may stay behind
    ib = renderer.render(Q0, b).rgb
    assert np.array_equal(ia, ib)


def test_scene_parts_show_up_and_are_never_robot(renderer, arm32):
    spec = _spec_for(renderer, arm32, 11)
    out = renderer.render(Q0, spec)
    shown = set(np.unique(out.geom_id[out.geom_id >= 0]).tolist())
    scene_ids = set(np.flatnonzero(renderer.scene_geoms).tolist())
    assert shown & scene_ids  # walls, table or clutter are in the picture
    assert not (out.robot & renderer.scene_geoms[np.maximum(out.geom_id, 0)]).any()
    assert out.rgb.std() > 5


def test_clutter_keeps_clear_of_the_arm(renderer, arm32):
    pts = arm32.surface_points(Q0, 200, 0)
    frame = renderer.scene_frame(pts, 0.27)
    ranges = SceneRanges(clutter_behind=(8, 8), clutter_front=(2, 2)).checked()
    for seed in range(5):
        spec = sample_scene(np.random.default_rng(seed), ranges, frame, 3, 4)
        for c in spec.clutter:
            assert np.min(np.linalg.norm(pts - c.pos, axis=1)) > c.size.min()


def test_lights_and_arm_colours_follow_the_ranges(renderer, arm32):
    frame = renderer.scene_frame(arm32.surface_points(Q0, 64, 0), 0.27)
    ranges = SceneRanges(lights=(2, 2), arm_colours=("white",), shadow_lights=1).checked()
    spec = sample_scene(np.random.default_rng(0), ranges, frame, 3, 4)
    assert len(spec.lights) == 2 and [lt.castshadow for lt in spec.lights] == [True, False]
    assert spec.arm is not None and spec.arm.mode == "white" and spec.arm.rgba[:3].min() >= 0.8
    out = renderer.render(Q0, spec)
    assert out.rgb[out.robot].mean() > 60  # a white arm is no longer black


def test_kelvin_colours():
    assert np.allclose(kelvin_to_rgb(6600), 1.0, atol=0.01)
    warm, cold = kelvin_to_rgb(2700), kelvin_to_rgb(9000)
    assert warm[0] > warm[2] and cold[2] > cold[0]


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [("backdrops", [0, 9], "backdrops"), ("arm_colours", ["pink"], "arm_colours"), ("lights", [2, 1], "lights"),
     ("bogus", 1, "bogus"), ("clutter_shapes", ["teapot"], "clutter_shapes")],
)
def test_bad_ranges_fail_naming_the_key(key, value, match):
    with pytest.raises(ValueError, match=match):
        SceneRanges.from_config({key: value})


def test_the_robot_is_drawn_before_the_scene_parts(arm32, textures):
    """The scene parts come after the robot's geoms (cheaper: their hidden fragments fail the depth test before
    they are shaded), nearest first, and every kind of part is seen in some frame."""
    renderer = SceneRenderer(robot_xml(), arm32.camera, 80, 64, textures, texture_size=16,
                             shadow_size=256, mask_size=32)
    assert int(renderer.moving_parts.max()) < int(np.flatnonzero(renderer.scene_geoms).min())
    ranges = SceneRanges(clutter_behind=(3, 6), clutter_front=(1, 3), lights=(1, 3), backdrops=(1, 3)).checked()
    shown = set()
    for q in arm32.sample_valid_poses(3, 2):
        q = q.astype(np.float64)
        frame = renderer.scene_frame(arm32.surface_points(q, 64, 0), 0.27)
        for seed in range(3):
            spec = sample_scene(np.random.default_rng(seed), ranges, frame, 3, len(renderer.moving_parts))
            ids = renderer.render(q, spec).geom_id
            shown |= {renderer.model.geom(int(i)).name for i in np.unique(ids) if i >= 0}
    assert {"scene_table", "scene_backdrop_0"} <= shown and any(n.startswith("scene_box") for n in shown), shown
    renderer.close()
