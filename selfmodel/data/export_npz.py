"""Write any project data set as a SelfSimRobot (FFKSM) ``.npz``, for FFKSM's own training code.

    python -m selfmodel.data.export_npz out=FILE.npz [data=sim|recorded|npz] [data.robot=arm.urdf ...]

Every config override of ``train.py`` that selects data applies (``data=...``, ``data.*``, ``seed``). The file
holds every frame of the data set (train, then val, then test; an npz data set keeps its own order):
``images`` the robot masks (robot = 1 on 0, float32), ``angles`` in degrees, ``focal`` in pixels, and ``poses``
(the camera-to-world, (4, 4)) whenever the camera is not FFKSM's (+x at 1 m looking at the origin). Reading the
written file (``data=npz``) and exporting it again gives the same file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hydra.utils import instantiate
from omegaconf import DictConfig

from selfmodel.base.commands import run_command
from selfmodel.data.npz import NpzData, camera_pose, ffksm_pose, write_npz
from selfmodel.data.sim import SPLIT_NAMES


def export_arrays(datamodule) -> NpzData:
    """The SelfSimRobot arrays of a set-up datamodule (see the module docstring)."""
    if hasattr(datamodule, "export_arrays"):
        return datamodule.export_arrays()
    datamodule.setup()
    renders = [datamodule.renders[s] for s in SPLIT_NAMES]
    images = np.concatenate([r.robot_mask for r in renders]).astype(np.float32)
    angles = np.degrees(np.concatenate([r.q for r in renders]).astype(np.float64))
    cam = datamodule.camera
    fx, fy, _, _ = cam.intrinsics()
    pose = camera_pose(cam)
    poses = None if np.allclose(pose, ffksm_pose(), atol=1e-9) else pose
    return NpzData(images, angles, float(fx), poses)


USAGE = "usage: python -m selfmodel.data.export_npz out=FILE.npz [data=... data.key=value ...]"


def export_from_config(cfg: DictConfig, choices: dict) -> int:
    """Write the data set that ``cfg.data`` selects to ``cfg.out`` (conf/export_npz.yaml)."""
    if not cfg.get("out"):
        raise ValueError(f"out is required; {USAGE}")
    path = Path(str(cfg.out))
    if path.suffix != ".npz":
        raise ValueError(f"out={path}: the file must end in .npz")
    dm = instantiate(cfg.data, background=None, noise=None)
    dm.setup()
    data = export_arrays(dm)
    write_npz(path, data)
    print(f"written: {path} ({len(data.images)} frames of {data.images.shape[1]} px, {data.angles.shape[1]} joints)")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_command("export_npz", export_from_config, argv, usage=USAGE)


if __name__ == "__main__":
    raise SystemExit(main())
