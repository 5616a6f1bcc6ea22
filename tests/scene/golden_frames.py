"""The reference scene frames of ``test_golden_frames.py``: what they are and how to write them again.

Four frames of ``background=scene`` at the defaults (every family mixed, every effect on, the camera jittered
per frame), on a small sensor and texture bank so that they render in about a second. Write them again only
when a change is meant to change what a scene looks like (and say so in the commit):

    python -m tests.scene.golden_frames
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from selfmodel.data.cache import RenderSet
from selfmodel.data.scenes import SceneBackground
from sim.arm import ArmSimulator

GOLDEN = Path(__file__).with_name("golden") / "scene_frames.npz"
RESOLUTION = 48
SETTINGS = {"families": "mixed", "width": 128, "height": 96, "texture_size": 16, "textures_per_family": 1,
            "shadow_size": 256, "workers": 1, "camera_jitter": "per_frame"}
POSES = np.array([[0.0, 0.0, 0.0, 0.0], [0.6, -0.4, 0.3, 0.2], [-0.8, 0.5, -0.6, 0.4], [1.2, 0.2, 0.7, -0.5]])


def render_golden() -> RenderSet:
    """The four frames, rendered now."""
    with ArmSimulator(resolution=RESOLUTION) as sim:
        return SceneBackground(**SETTINGS).render_split(sim, POSES, "val", seed=3, progress=False)


def main() -> None:
    r = render_golden()
    GOLDEN.parent.mkdir(exist_ok=True)
    np.savez_compressed(GOLDEN, rgb=r.rgb, robot_mask=r.robot_mask, body_mask=r.body_mask)
    print(f"wrote {GOLDEN}")


if __name__ == "__main__":
    main()
