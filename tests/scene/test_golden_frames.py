"""Scene frames keep their pixels: two frames of every scene family rendered now against the ones stored in
``tests/scene/golden/`` (written by ``python -m tests.scene.golden_frames``, which says how).

The spec draws are tested on their own (``test_scene_camera_and_body.py``); this catches what they cannot: a
reordered camera-model effect, a changed texture bank, a light or material that renders differently. The arm
covers ~2 % of a frame, so it has a bound of its own (its pixels' mean difference), or a change to its
material alone would pass. The tolerances allow another machine's rasteriser a few edge pixels, far below what
another scene or another material differs by (the second test).
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.scene.golden_frames import GOLDEN, render_golden

MAX_MEAN_ABS = 2.0  # per frame, in 0-255
MAX_ARM_MEAN_ABS = 5.0  # per frame, over the arm's whole silhouette (body_mask), in 0-255
MAX_MASK_PIXELS = 3  # per frame, of 48 x 48


def _differences(frames: dict[str, np.ndarray], golden: dict) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: mean absolute difference over the frame and over the stored frame's arm (0-255)."""
    diff = np.abs(frames["rgb"].astype(np.int16) - golden["rgb"].astype(np.int16)).mean(axis=-1)
    arm = golden["body_mask"]
    return diff.mean(axis=(1, 2)), (diff * arm).sum(axis=(1, 2)) / arm.sum(axis=(1, 2))


@pytest.fixture(scope="module")
def golden():
    with np.load(GOLDEN) as f:
        return {k: f[k] for k in f.files}


def test_scene_frames_are_the_stored_ones(golden):
    frames = render_golden()
    mean_abs, arm_abs = _differences(frames, golden)
    assert (mean_abs <= MAX_MEAN_ABS).all(), f"frames moved by {mean_abs.round(2)} (0-255); see golden_frames.py"
    assert (arm_abs <= MAX_ARM_MEAN_ABS).all(), f"the arm moved by {arm_abs.round(2)} (0-255)"
    for name in ("robot_mask", "body_mask"):
        count = (frames[name] != golden[name]).sum(axis=(1, 2))
        assert (count <= MAX_MASK_PIXELS).all(), f"{name} differs in {count} pixels per frame"
    assert (golden["body_mask"].sum(axis=(1, 2)) > 30).all()  # the arm is in every stored frame


def test_the_tolerance_tells_other_scenes_and_other_materials_apart(golden):
    # The same poses in another seed's scenes fail it by far; so does every frame without its JPEG step, and a
    # less specular arm fails the arm's bound (the frame's mean hardly moves: the arm is small).
    other = render_golden(seed=4)
    raw = render_golden(sensor={"enabled": ["exposure", "gamma", "white_balance", "vignetting", "defocus",
                                            "motion", "noise"]})
    matte = render_golden(scene={"arm_specular": [0.0, 0.05]})
    assert (_differences(other, golden)[0] > 5 * MAX_MEAN_ABS).all()
    assert (_differences(raw, golden)[0] > 2 * MAX_MEAN_ABS).all()
    frame_abs, arm_abs = _differences(matte, golden)
    assert frame_abs.max() < MAX_MEAN_ABS < 2 * MAX_ARM_MEAN_ABS < arm_abs.max()
