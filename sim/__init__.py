"""The simulated 4-DOF arm (MuJoCo): renders, masks, depth and exact ground truth per joint configuration.

The one place that sets ``MUJOCO_GL``: every use of MuJoCo in the project goes through ``sim``, whose
``__init__`` runs before any of its modules imports ``mujoco``; entry points need not set it.
"""

import os

# Headless rendering: MuJoCo picks its GL backend when it is first imported (an exported but empty value
# counts as unset, or MuJoCo would look for a display).
if not os.environ.get("MUJOCO_GL"):
    os.environ["MUJOCO_GL"] = "egl"
# Single-threaded llvmpipe: as fast for 100x100 frames, and a process forked after rendering (DataLoader
# workers) can still render; with worker threads Mesa hangs in the child. Read when the first context opens.
os.environ.setdefault("LP_NUM_THREADS", "0")

from sim.arm import (  # noqa: E402
    DEFAULT_CAMERA,
    JOINT_LIMITS,
    WORKSPACE_CENTER,
    WORKSPACE_RADIUS,
    ArmSimulator,
    RenderOutput,
    check_joint_angles,
    sample_valid_poses,
)
from sim.camera import CameraSpec  # noqa: E402
from sim.camera_file import load_camera, save_camera  # noqa: E402
from sim.damage import VARIANTS  # noqa: E402
from sim.robot import robot_xml, source_fingerprint  # noqa: E402

__all__ = [
    "DEFAULT_CAMERA",
    "JOINT_LIMITS",
    "VARIANTS",
    "WORKSPACE_CENTER",
    "WORKSPACE_RADIUS",
    "ArmSimulator",
    "CameraSpec",
    "RenderOutput",
    "check_joint_angles",
    "load_camera",
    "robot_xml",
    "sample_valid_poses",
    "save_camera",
    "source_fingerprint",
]
