"""Composing the project's Hydra config in tests, as the entry points do."""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, open_dict

from selfmodel.ffksm.module import FFKSMModule
from sim.camera_file import camera_to_mapping

CONF_DIR = str(Path(__file__).resolve().parents[1] / "conf")

# Small but real: 32x32 frames, a few poses, a few steps.
TINY = [
    "data.resolution=32",
    "data.n_train=40",
    "data.n_val=8",
    "data.n_test=8",
    "data.batch_size=8",
    "data.val_subset=4",
    "data.progress=false",
    "trainer.max_steps=6",
    "trainer.val_check_interval=3",
    "trainer.log_every_n_steps=1",
    "trainer.enable_progress_bar=false",
    "model.module.rays_per_image=32",
    "model.module.warmup_steps=2",
    "model.module.field.width=16",
    "model.module.field.num_frequencies=4",
    "model.module.renderer.num_samples=8",
    "model.evaluation.n_3d_poses=2",
    "model.evaluation.voxel_resolution=16",
    "model.evaluation.n_surface_points=200",
    "model.evaluation.n_picture_poses=2",
]


def compose_config(out_dir: Path, cache_dir: Path | None, overrides: list[str] = ()) -> DictConfig:
    """The config as train.py composes it, writing into ``out_dir``; ``cache_dir`` None: the cache location
    conf/config.yaml resolves."""
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(config_name="config", overrides=list(overrides), return_hydra_config=True)
    HydraConfig().set_config(cfg)
    with open_dict(cfg):
        cfg.paths.output_dir = str(out_dir)
        if cache_dir is not None:
            cfg.paths.cache_dir = str(cache_dir)
        del cfg["hydra"]
    return cfg


@contextmanager
def mounted_tmpfs(folder: Path, options: str, why: str) -> Iterator[Path]:
    """``folder`` as a tmpfs mounted with ``options`` (``size=2m``, ``ro,size=1m``) for the ``with`` block, unmounted
    after; the test is skipped (saying ``why`` it needs one) where this process cannot mount (not root)."""
    folder.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)],
                                           capture_output=True).returncode != 0:
        pytest.skip(f"needs {why} (mounting a tmpfs)")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=False)


def small_ffksm(dm, **kw):
    """A small FFKSMModule (width 32, 6 octaves, 12 samples, softplus) on the camera and workspace of ``dm``."""
    return FFKSMModule(
        camera=camera_to_mapping(dm.camera),
        field=dict(width=32, num_frequencies=6, density_bias=-3.0),
        renderer=dict(num_samples=12, workspace_radius=dm.workspace_radius, activation="softplus"),
        **kw,
    )
