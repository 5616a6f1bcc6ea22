import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from selfmodel.run.evaluate import evaluate
from selfmodel.run.train import train
from tests.helpers import TINY, compose_config

ROOT = Path(__file__).resolve().parents[1]
FFKSM_KEYS = {
    "test/mask_mse",
    "test/nn_mask_mse",
    "test/random_mask_mse",
    "test/mask_mse_ratio_nn",
    "test/chamfer_l2",
    "test/voxel_iou",
    "test/ee_error_m",
    "test/iou",
    "test/f1",
}


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    cache = tmp_path_factory.mktemp("cache")
    cfg = compose_config(out, cache, TINY)
    metrics = train(cfg)
    return out, cache, metrics


def test_train_writes_metrics_config_and_checkpoint(trained_run):
    out, _, metrics = trained_run
    on_disk = json.loads((out / "metrics.json").read_text())
    assert set(on_disk) >= FFKSM_KEYS
    assert on_disk["test/mask_mse"] == pytest.approx(metrics["test/mask_mse"])
    assert (out / "config_resolved.yaml").is_file()
    assert (out / "checkpoints" / "last.ckpt").is_file()
    assert (out / "test_masks.png").is_file()
    # White background, no noise: FFKSM's colour threshold gives exactly the ground truth masks.
    assert on_disk["test/train_mask_iou"] == 1.0


def test_evaluate_rescores_the_checkpoint_with_the_same_numbers(trained_run, tmp_path):
    out, cache, metrics = trained_run
    cfg = compose_config(tmp_path, cache, TINY + [f"ckpt_path={out / 'checkpoints' / 'last.ckpt'}"])
    again = evaluate(cfg)
    assert again["test/mask_mse"] == pytest.approx(metrics["test/mask_mse"], rel=1e-5)
    assert again["test/nn_mask_mse"] == pytest.approx(metrics["test/nn_mask_mse"], rel=1e-6)


def test_a_checkpoint_of_another_model_is_refused(trained_run, tmp_path):
    out, cache, _ = trained_run
    ckpt = torch.load(out / "checkpoints" / "last.ckpt", weights_only=False)
    ckpt["selfmodel"]["kind"] = "segmenter"
    torch.save(ckpt, tmp_path / "other.ckpt")
    cfg = compose_config(tmp_path, cache, TINY + [f"ckpt_path={tmp_path / 'other.ckpt'}"])
    with pytest.raises(ValueError, match="holds a 'segmenter' model"):
        evaluate(cfg)
    (tmp_path / "junk.ckpt").write_bytes(b"not a checkpoint")
    cfg = compose_config(tmp_path, cache, TINY + [f"ckpt_path={tmp_path / 'junk.ckpt'}"])
    with pytest.raises(ValueError, match="cannot be read"):
        evaluate(cfg)


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "train.py"), *args, f"hydra.run.dir={cwd}"],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def test_out_of_range_values_fail_with_one_clear_line(tmp_path):
    res = _cli("data.resolution=0", cwd=tmp_path)
    assert res.returncode == 2
    assert "error: data.resolution must be an integer >= 8, got 0" in res.stderr
    assert "Traceback" not in res.stderr


def test_unknown_config_values_fail_naming_the_choices(tmp_path):
    res = _cli("noise=pepper", cwd=tmp_path)
    assert res.returncode == 2  # one line since the entry points' preflight (selfmodel/config/preflight.py)
    assert "noise/pepper" in res.stderr and "allowed: blur, gauss, none" in res.stderr
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr


def test_resuming_from_a_checkpoint_of_another_network_names_the_setting(trained_run, tmp_path):
    out, cache, _ = trained_run
    ckpt = out / "checkpoints" / "last.ckpt"
    cfg = compose_config(tmp_path, cache, TINY + [f"ckpt_path={ckpt}", "model.module.field.width=8"])
    expected = r"field.width=16 in the checkpoint, 8 in the config\): add model.module.field.width=16$"
    with pytest.raises(ValueError, match=expected):
        train(cfg)
