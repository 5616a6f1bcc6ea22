"""Values each within its range but impossible together are refused by the config check, before any work, in
one line naming the keys: image operations that do not fit the image (each built stage is run once on an image
of ``data.resolution``), and a self-model whose joint count is not the data's."""

import subprocess
import sys
from pathlib import Path

import pytest

from selfmodel.run.config_check import ConfigError, check_config
from tests.helpers import TINY, compose_config

ROOT = Path(__file__).resolve().parents[2]

TOO_BIG_FOR_THE_IMAGE = [
    # the case, then other stages and settings it does not list
    (["data.resolution=8", "noise=blur", "noise.sigma=3"], r"^noise does not fit data.resolution=8: .*noise.sigma"),
    (["data.resolution=8", "noise=blur", "noise.kernel_size=19"], r"^noise does not fit data.resolution=8: .*19"),
    (["data.resolution=8", "denoise=nlm", "denoise.search_size=21"],
     r"^denoise does not fit data.resolution=8: .*denoise.search_size 21"),
    (["data.resolution=8", "denoise=nlm", "denoise.patch_size=11"],
     r"^denoise does not fit data.resolution=8: .*denoise.patch_size 11"),
    (["data.resolution=8", "denoise=wiener", "denoise.sigma=4"], r"^denoise does not fit data.resolution=8: PSF"),
    (["data.resolution=8", "denoise=nlm_iftsvm"], r"^denoise does not fit data.resolution=8: .*search_size"),
    (["data.resolution=8", "noise=blur", "noise.sigma=3", "denoise=matched"], r"^noise does not fit"),
]


@pytest.mark.parametrize("overrides,message", TOO_BIG_FOR_THE_IMAGE, ids=lambda v: " ".join(v) if
                         isinstance(v, list) else "")
def test_an_operation_larger_than_the_image_is_refused_naming_its_keys(tmp_path, overrides, message):
    cfg = compose_config(tmp_path / "run", tmp_path / "cache", TINY + overrides)
    with pytest.raises(ConfigError, match=message) as info:
        check_config(cfg, "train")
    text = str(info.value)
    assert "\n" not in text and "data.resolution" in text and "raise data.resolution" in text
    assert not (tmp_path / "run").exists() and not (tmp_path / "cache").exists()  # nothing rendered or written


def test_the_same_operations_pass_on_an_image_they_fit(tmp_path):
    for overrides in (["data.resolution=32", "noise=blur", "noise.sigma=3"],
                      ["data.resolution=32", "denoise=nlm", "denoise.search_size=21"]):
        check_config(compose_config(tmp_path, tmp_path, TINY + overrides), "train")


def test_a_scoring_run_checks_its_stages_too(tmp_path):
    cfg = compose_config(tmp_path / "run", tmp_path / "cache", ["model=denoise", "data.resolution=8", "noise=gauss",
                                                                "denoise=nlm", "denoise.search_size=15"])
    with pytest.raises(ConfigError, match=r"^denoise does not fit data.resolution=8"):
        check_config(cfg, "evaluate")


def test_the_segmenters_held_out_grid_is_checked_on_its_images(tmp_path):
    cfg = compose_config(tmp_path / "run", tmp_path / "cache",
                         ["model=segmenter", "data.resolution=8", "model.evaluation.heldout_grid=true",
                          "+model.evaluation.grid.corruptions.big_blur={_target_: selfmodel.corrupt.noise.GaussianBlur,"
                          " sigma: 4.0}"])
    with pytest.raises(ConfigError, match=r"^model.evaluation.grid.corruptions.big_blur does not fit "
                                          r"data.resolution=8"):
        check_config(cfg, "train")


JOINTS = [
    (["model.module.field.n_joints=7"], r"^model.module.field.n_joints=7 but the data has 4 joints"),
    (["model.module.field.n_joints=3"], r"^model.module.field.n_joints=3 but the data has 4 joints"),
]


@pytest.mark.parametrize("overrides,message", JOINTS, ids=lambda v: " ".join(v) if isinstance(v, list) else "")
def test_a_joint_count_that_is_not_the_datas_is_refused(tmp_path, overrides, message):
    cfg = compose_config(tmp_path / "run", tmp_path / "cache", TINY + overrides)
    with pytest.raises(ConfigError, match=message) as info:
        check_config(cfg, "train")
    assert "\n" not in str(info.value) and "model.module.field.n_joints=null" in str(info.value)
    check_config(compose_config(tmp_path, tmp_path, TINY + ["model.module.field.n_joints=4"]), "train")


def test_a_joint_count_is_checked_against_a_robot_file_and_an_npz(tmp_path):
    from tests.robust.robots import two_joint_urdf, write_two_joint_npz

    urdf = two_joint_urdf(tmp_path)
    cfg = compose_config(tmp_path / "run", tmp_path / "cache", TINY + [f"data.robot={urdf}",
                                                                        "model.module.field.n_joints=4"])
    with pytest.raises(ConfigError, match=r"^model.module.field.n_joints=4 but the data has 2 joints"):
        check_config(cfg, "train")
    npz = write_two_joint_npz(tmp_path / "two.npz")
    file_data = [o for o in TINY if not o.startswith("data.n_")]  # a file's split comes from data.fractions
    cfg = compose_config(tmp_path / "run", tmp_path / "cache", file_data + ["data=npz", f"data.path={npz}",
                                                                             "model.module.field.n_joints=3"])
    with pytest.raises(ConfigError, match=r"^model.module.field.n_joints=3 but the data has 2 joints"):
        check_config(cfg, "train")


def test_the_command_line_refuses_before_rendering(tmp_path):
    res = subprocess.run([sys.executable, str(ROOT / "train.py"), *TINY, "data.resolution=8", "noise=blur",
                          "noise.sigma=3", f"paths.cache_dir={tmp_path / 'cache'}",
                          f"hydra.run.dir={tmp_path / 'run'}"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr[-2000:]
    assert res.stderr.strip().splitlines()[-1].startswith("error: noise does not fit data.resolution=8: ")
    assert not (tmp_path / "cache").exists()  # nothing was rendered
