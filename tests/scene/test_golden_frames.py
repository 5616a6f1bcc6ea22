"""Scene frames keep their pixels: four frames of ``background=scene`` rendered now against the ones stored in
``tests/scene/golden/`` (written by ``python -m tests.scene.golden_frames``).

The spec draws are tested on their own (``test_scene_camera_and_body.py``); this catches what they cannot: a
reordered camera-model effect, a changed texture bank, a light or material that renders differently. The
tolerance allows another machine's rasteriser a few edge pixels, far below what another scene differs by.
"""

from __future__ import annotations

import numpy as np
import pytest

from selfmodel.data.scenes import SceneBackground
from sim.arm import ArmSimulator
from tests.scene.golden_frames import GOLDEN, POSES, RESOLUTION, SETTINGS, render_golden

MAX_MEAN_ABS = 2.0  # per frame, in 0-255
MAX_MASK_PIXELS = 3  # per frame, of 48 x 48


def _differences(rgb: np.ndarray, masks: dict[str, np.ndarray], golden: dict) -> tuple[np.ndarray, dict]:
    mean_abs = np.abs(rgb.astype(np.int16) - golden["rgb"].astype(np.int16)).mean(axis=(1, 2, 3))
    pixels = {k: (m != golden[k]).sum(axis=(1, 2)) for k, m in masks.items()}
    return mean_abs, pixels


@pytest.fixture(scope="module")
def golden():
    with np.load(GOLDEN) as f:
        return {k: f[k] for k in f.files}


def test_scene_frames_are_the_stored_ones(golden):
    r = render_golden()
    mean_abs, pixels = _differences(r.rgb, {"robot_mask": r.robot_mask, "body_mask": r.body_mask}, golden)
    assert (mean_abs <= MAX_MEAN_ABS).all(), f"frames moved by {mean_abs.round(2)} (0-255); see golden_frames.py"
    for name, count in pixels.items():
        assert (count <= MAX_MASK_PIXELS).all(), f"{name} differs in {count} pixels per frame"
    assert (golden["body_mask"].sum(axis=(1, 2)) > 30).all()  # the arm is in every stored frame


def test_the_tolerance_tells_other_scenes_and_one_missing_effect_apart(golden):
    # The same poses in another seed's scenes fail it by far; so does every frame without its JPEG step alone.
    no_jpeg = ["exposure", "gamma", "white_balance", "vignetting", "defocus", "motion", "noise"]
    with ArmSimulator(resolution=RESOLUTION) as sim:
        other = SceneBackground(**SETTINGS).render_split(sim, POSES, "val", seed=4, progress=False)
        raw = SceneBackground(**SETTINGS, sensor={"enabled": no_jpeg}).render_split(
            sim, POSES, "val", seed=3, progress=False)
    assert (_differences(other.rgb, {}, golden)[0] > 10 * MAX_MEAN_ABS).all()
    assert (_differences(raw.rgb, {}, golden)[0] > 2 * MAX_MEAN_ABS).all()
