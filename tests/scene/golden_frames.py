"""The reference scene frames of ``test_golden_frames.py``: what they are and how to write them again.

Two frames of every scene family (``random`` and the eight hard ones, each family's own lights, materials,
clutter and camera-model ranges, every effect on, the camera jittered per frame; the second pose of a pair
moves from the first, so the ``motion`` family's blur has a direction), on a small sensor and texture bank so
that they render in a few seconds. They were written with Mesa's llvmpipe through EGL (``MUJOCO_GL=egl``, the
set-up's packages); another rasteriser may move a few edge pixels, which the test's tolerance allows. Write them
again only when a change is meant to change what a scene looks like (and say so in the commit):

    python -m tests.scene.golden_frames
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from selfmodel.background.scene import SceneBackground
from selfmodel.background.scene_families import RECORDING_FAMILIES, SCENE_FAMILIES
from sim.arm import ArmSimulator

GOLDEN = Path(__file__).with_name("golden") / "scene_frames.npz"
RESOLUTION = 48
FAMILIES = tuple(f for f in SCENE_FAMILIES if f not in RECORDING_FAMILIES)  # one frame: a plain scene
SETTINGS = {"width": 128, "height": 96, "texture_size": 16, "textures_per_family": 1, "shadow_size": 256,
            "workers": 1, "camera_jitter": "per_frame"}
POSES = np.array([[0.0, 0.0, 0.0, 0.0], [0.6, -0.4, 0.3, 0.2], [-0.8, 0.5, -0.6, 0.4], [1.2, 0.2, 0.7, -0.5],
                  [0.3, 0.6, -0.2, -0.3], [-0.4, -0.3, 0.5, 0.6]])
PAIR = 2  # frames per family


def family_poses(k: int) -> np.ndarray:
    """The two poses of the ``k``-th family (the table above, taken in turn)."""
    return POSES[[(PAIR * k + j) % len(POSES) for j in range(PAIR)]]


def render_golden(seed: int = 3, scene: dict | None = None, sensor: dict | None = None) -> dict[str, np.ndarray]:
    """Every family's frames, rendered now (another ``seed``, ``scene`` or ``sensor`` settings: the test's
    controls): ``rgb`` (N, 48, 48, 3) uint8, ``robot_mask`` and ``body_mask`` (N, 48, 48) bool, family by
    family."""
    out: dict[str, list] = {"rgb": [], "robot_mask": [], "body_mask": []}
    with ArmSimulator(resolution=RESOLUTION) as sim:
        for k, family in enumerate(FAMILIES):
            r = SceneBackground(families=[family], scene=scene, sensor=sensor, **SETTINGS).render_split(
                sim, family_poses(k), "val", seed=seed, progress=False)
            out["rgb"].append(r.rgb)
            out["robot_mask"].append(r.robot_mask)
            out["body_mask"].append(r.body())
    return {k: np.concatenate(v) for k, v in out.items()}


def main() -> None:
    frames = render_golden()
    GOLDEN.parent.mkdir(exist_ok=True)
    np.savez_compressed(GOLDEN, **frames)
    print(f"wrote {GOLDEN}")


if __name__ == "__main__":
    main()
