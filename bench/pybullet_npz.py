"""A SelfSimRobot-format set rendered by another simulator: pybullet's KUKA iiwa as an FFKSM-like 4-DOF arm.

    PYTHONPATH=/path/to/pybullet python bench/pybullet_npz.py OUT.npz [--frames 10000]

pybullet is not a dependency of the project (install it anywhere, e.g. ``pip install --target DIR pybullet``).
The iiwa (pybullet_data/kuka_iiwa/model.urdf) is scaled by 0.3 and placed with its shoulder (joints 1 and 2 meet
0.36 m up) at the origin; joints 1 (yaw), 2, 4 and 6 (pitches) move within +-90 degrees, the others stay at 0;
self-colliding poses are dropped. pybullet's TinyRenderer draws the segmentation of the whole robot, base
included, at 100 x 100 from FFKSM's camera (+x at 1 m looking at the origin, z up, vertical FOV 42 degrees),
written as images = robot 1 on 0, angles in degrees, focal in pixels.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from selfmodel.data.npz import NpzData, write_npz  # noqa: E402

SCALE = 0.3
SHOULDER = 0.36
JOINTS = (0, 1, 3, 5)  # lbr_iiwa_joint_1, _2, _4, _6
SIZE = 100
FOVY = 42.0


def make(out: Path, frames: int, seed: int = 0) -> None:
    import pybullet as p
    import pybullet_data

    p.connect(p.DIRECT)
    robot = p.loadURDF(str(Path(pybullet_data.getDataPath()) / "kuka_iiwa" / "model.urdf"),
                       basePosition=[0, 0, -SHOULDER * SCALE], useFixedBase=True, globalScaling=SCALE,
                       flags=p.URDF_USE_SELF_COLLISION)
    view = p.computeViewMatrix([1, 0, 0], [0, 0, 0], [0, 0, 1])
    proj = p.computeProjectionMatrixFOV(FOVY, 1.0, 0.05, 3.0)
    g = np.random.default_rng(seed)
    images, angles = [], []
    while len(images) < frames:
        q = g.uniform(-90.0, 90.0, 4)
        for j, v in zip(JOINTS, q, strict=True):
            p.resetJointState(robot, j, math.radians(v))
        p.performCollisionDetection()
        if any(abs(c[3] - c[4]) > 1 for c in p.getContactPoints(robot, robot)):
            continue
        _, _, _, _, seg = p.getCameraImage(SIZE, SIZE, view, proj, renderer=p.ER_TINY_RENDERER)
        images.append((np.asarray(seg).reshape(SIZE, SIZE) >= 0).astype(np.float32))
        angles.append(q)
        if len(images) % 1000 == 0:
            print(f"{len(images)} frames")
    focal = 0.5 * SIZE / math.tan(math.radians(FOVY / 2))
    data = NpzData(np.stack(images), np.stack(angles), focal)
    write_npz(out, data)
    print(f"written: {out} ({frames} frames, robot on {data.images.mean():.2%} of pixels)")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    n = int(sys.argv[sys.argv.index("--frames") + 1]) if "--frames" in sys.argv else 10_000
    make(Path(sys.argv[1]), n)
