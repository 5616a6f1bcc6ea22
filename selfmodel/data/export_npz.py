"""Write any project data set as a SelfSimRobot (FFKSM) ``.npz``, for FFKSM's own training code.

    python -m selfmodel.data.export_npz out=FILE.npz [data=sim|recorded|npz] [data.robot=arm.urdf ...]

Every config override of ``train.py`` that selects data applies (``data=...``, ``data.*``, ``seed``). The file
holds every frame of the data set (train, then val, then test; an npz data set keeps its own order):
``images`` the robot masks (robot = 1 on 0, float32), ``angles`` in degrees, ``focal`` in pixels, and ``poses``
(the camera-to-world, (4, 4)) whenever the camera is not FFKSM's (+x at 1 m looking at the origin). Reading the
written file (``data=npz``) and exporting it again gives the same file.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf.errors import OmegaConfBaseException

from selfmodel.data.npz import NpzData, camera_pose, ffksm_pose, write_npz
from selfmodel.data.sim import SPLIT_NAMES

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"


def _user_error(err: BaseException) -> BaseException | None:
    """The ValueError / FileNotFoundError / config error behind ``err`` (Hydra wraps constructors' errors)."""
    seen = err
    while seen is not None:
        if isinstance(seen, (ValueError, FileNotFoundError, OmegaConfBaseException)) and \
                type(seen).__module__.split(".")[0] != "hydra":
            return seen
        seen = seen.__cause__ or seen.__context__
    return None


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


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    out = [a for a in argv if a.startswith("out=")]
    overrides = [a for a in argv if not a.startswith("out=")]
    try:
        if len(out) != 1 or not out[0][4:]:
            raise ValueError("usage: python -m selfmodel.data.export_npz out=FILE.npz [data=... data.key=value ...]")
        path = Path(out[0][4:])
        if path.suffix != ".npz":
            raise ValueError(f"out={path}: the file must end in .npz")
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose("config", overrides=["paths.cache_dir=.cache", "paths.output_dir=.", *overrides])
        dm = instantiate(cfg.data, background=None, noise=None)
        dm.setup()
        data = export_arrays(dm)
        write_npz(path, data)
    except Exception as err:  # noqa: BLE001 - user errors become one line; anything else is re-raised
        shown = _user_error(err)
        if shown is None:
            raise
        print(f"error: {shown}", file=sys.stderr)
        return 2
    print(f"written: {path} ({len(data.images)} frames of {data.images.shape[1]} px, {data.angles.shape[1]} joints)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
