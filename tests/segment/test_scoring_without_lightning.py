"""``evaluate.py model=segmenter`` scores without Lightning (issue 17): the network from the checkpoint, the
config checked without importing the training side, the CSV logger's row written by the project; and the
same masks, errors and files as the LightningModule path."""

from __future__ import annotations

import inspect
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from lightning.pytorch.loggers import CSVLogger

from selfmodel.data.labelled import write_labelled
from selfmodel.run.config_check import check_config
from selfmodel.segment.build import build_segmenter
from selfmodel.segment.learned import DEFAULT_CHECKPOINT, SEGMENTER_SETTINGS, segmenter_from_checkpoint
from selfmodel.segment.module import SegmenterModule
from selfmodel.training.lightning_data import TrainingData
from selfmodel.training.loggers import write_csv_row
from tests.helpers import compose_config

ROOT = Path(__file__).resolve().parents[2]


def _shipped() -> dict:
    return torch.load(DEFAULT_CHECKPOINT, map_location="cpu", weights_only=False)


def test_the_settings_list_is_the_training_modules_parameters():
    params = [n for n in inspect.signature(SegmenterModule.__init__).parameters if n != "self"]
    assert sorted(SEGMENTER_SETTINGS) == sorted(params)


def test_the_scored_network_gives_the_training_modules_masks(tmp_path):
    trained = _shipped()
    cfg = compose_config(tmp_path, tmp_path, ["model=segmenter", f"ckpt_path={DEFAULT_CHECKPOINT}"])
    plain = segmenter_from_checkpoint(cfg, trained)
    module = build_segmenter(cfg, SimpleNamespace(motion_cue=False), trained=trained).eval()
    images = torch.rand(3, 3, 40, 40, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        assert torch.equal(plain(images), module(images))
    assert not isinstance(plain, SegmenterModule)


def test_a_network_setting_or_key_the_checkpoint_does_not_have_is_one_line(tmp_path):
    trained = _shipped()
    cfg = compose_config(tmp_path, tmp_path, ["model=segmenter", f"ckpt_path={DEFAULT_CHECKPOINT}",
                                              "model.module.width=8"])
    with pytest.raises(ValueError, match=r"width=12 in the checkpoint, 8 in the config\): add model.module.width=12$"):
        segmenter_from_checkpoint(cfg, trained)
    cfg = compose_config(tmp_path, tmp_path, ["model=segmenter", f"ckpt_path={DEFAULT_CHECKPOINT}",
                                              "+model.module.widht=8"])
    with pytest.raises(ValueError, match=r"^model.module.widht is not a setting of the segmenter; allowed: pe_bands"):
        segmenter_from_checkpoint(cfg, trained)
    cfg = compose_config(tmp_path, tmp_path, ["model=segmenter", f"ckpt_path={DEFAULT_CHECKPOINT}",
                                              "model.motion_cue=true"])
    with pytest.raises(ValueError, match="motion_cue"):
        segmenter_from_checkpoint(cfg, trained)


def test_the_evaluate_check_still_refuses_a_bad_csv_logger_key(tmp_path):
    cfg = compose_config(tmp_path, tmp_path, ["model=segmenter", f"ckpt_path={DEFAULT_CHECKPOINT}",
                                              "+logger.csv.bogus=1"])
    with pytest.raises(ValueError, match=r"^logger.csv.bogus is not a setting of CSVLogger \(logger.csv\); allowed"):
        check_config(cfg, "evaluate")


def test_the_csv_row_is_lightnings(tmp_path):
    metrics = {"test/iou": 0.4624312, "test/f1": 0.6324, "time/score_s": 9.5, "time/total_s": 14.0}
    for node in ({"save_dir": str(tmp_path / "a"), "name": "csv", "version": ""},
                 {"save_dir": str(tmp_path / "b"), "name": "csv", "version": 3, "prefix": "eval"},
                 {"save_dir": str(tmp_path / "c"), "name": "csv", "version": None}):
        theirs = CSVLogger(**node)
        theirs.log_metrics(metrics)
        theirs.finalize("success")
        ours_dir = {**node, "save_dir": node["save_dir"] + "_ours"}
        ours = write_csv_row(ours_dir, metrics)
        theirs_file = Path(theirs.log_dir) / "metrics.csv"
        assert ours.relative_to(ours_dir["save_dir"]) == theirs_file.relative_to(node["save_dir"])
        assert ours.read_bytes() == theirs_file.read_bytes()


def test_training_data_is_the_wrapped_module_to_lightning():
    frames = SimpleNamespace(resolution=16, setup=lambda stage=None: None, train_dataloader=lambda: "train",
                             val_dataloader=lambda: "val", test_dataloader=lambda: "test")
    dm = TrainingData(frames)
    assert dm.resolution == 16 and dm.train_dataloader() == "train" and dm.test_dataloader() == "test"
    with pytest.raises(AttributeError):
        _ = dm.no_such_attribute


def test_evaluate_py_scores_a_folder_without_importing_lightning(tmp_path):
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (6, 24, 24, 3), dtype=np.uint8)
    masks = np.zeros((6, 24, 24), bool)
    masks[:, 6:18, 10:13] = True
    folder = write_labelled(tmp_path / "set", frames, masks, rng.uniform(-1, 1, (6, 4)).astype(np.float32),
                            ["dark"] * 3 + ["lab"] * 3)
    out = tmp_path / "run"
    code = (
        "import runpy, sys\n"
        f"sys.argv = ['evaluate.py', 'model=segmenter', 'ckpt_path={DEFAULT_CHECKPOINT}', 'data=labelled',\n"
        f"            'data.path={folder}', 'data.progress=false', 'hydra.run.dir={out}']\n"
        "runpy.run_path('evaluate.py', run_name='__main__')\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'lightning', 'pytorch_lightning', 'torchmetrics'}))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == "[]"
    metrics = json.loads((out / "metrics.json").read_text())
    assert 0.0 <= metrics["test/dark/iou"] <= 1.0 and 0.0 <= metrics["test/lab/color_f1"] <= 1.0
    header = (out / "csv" / "metrics.csv").read_text().splitlines()[0].split(",")
    assert header == sorted(header) and "test/iou" in header and "step" in header


def _evaluate_cfg(tmp_path, *extra):
    return compose_config(tmp_path, tmp_path, ["model=segmenter", f"ckpt_path={DEFAULT_CHECKPOINT}", *extra])


def test_evaluate_checks_what_it_builds_and_train_still_checks_everything(tmp_path):
    # null where the constructor takes it: evaluate does not read the trainer, so it does not refuse it either
    check_config(_evaluate_cfg(tmp_path, "trainer.log_every_n_steps=null"), "evaluate")
    with pytest.raises(ValueError, match=r"^trainer.max_steps must be an integer >= 1"):
        check_config(_evaluate_cfg(tmp_path, "trainer.max_steps=0"), "evaluate")  # ranges hold everywhere
    bad_grid = "model.evaluation.grid.backgrounds.clutter_unseen.families=nope"
    check_config(_evaluate_cfg(tmp_path, bad_grid), "evaluate")  # the grid is not scored: not built
    with pytest.raises(ValueError, match=r"^model.evaluation.grid.backgrounds.clutter_unseen.families"):
        check_config(_evaluate_cfg(tmp_path, bad_grid, "model.evaluation.heldout_grid=true"), "evaluate")
    with pytest.raises(ValueError, match=r"^model.evaluation.grid.backgrounds.clutter_unseen.families"):
        check_config(compose_config(tmp_path, tmp_path, ["model=segmenter", bad_grid]), "train")
    with pytest.raises(ValueError, match=r"^logger.csv.save_dir must be a folder"):
        check_config(_evaluate_cfg(tmp_path, "logger.csv.save_dir=null"), "evaluate")


def test_another_target_for_the_segmenter_is_refused(tmp_path):
    cfg = _evaluate_cfg(tmp_path, "model.module._target_=selfmodel.ffksm.module.FFKSMModule")
    with pytest.raises(ValueError, match=r"^model.module._target_ must be selfmodel.segment.module.SegmenterModule"):
        segmenter_from_checkpoint(cfg, _shipped())


def test_evaluate_with_a_lightning_logger_writes_its_results(tmp_path):
    """A logger other than CSV (TensorBoard here) is built before scoring and given the final row."""
    from selfmodel.run.evaluate import evaluate

    rng = np.random.default_rng(1)
    folder = write_labelled(tmp_path / "set", rng.integers(0, 256, (4, 24, 24, 3), dtype=np.uint8),
                            np.zeros((4, 24, 24), bool), rng.uniform(-1, 1, (4, 4)).astype(np.float32))
    out = tmp_path / "run"
    metrics = evaluate(compose_config(out, tmp_path / "cache", [
        "model=segmenter", f"ckpt_path={DEFAULT_CHECKPOINT}", "data=labelled", f"data.path={folder}",
        "data.progress=false", "logger=tensorboard",
    ]))
    assert (out / "metrics.json").is_file() and "test/iou" in metrics
    assert any((out / "tensorboard").rglob("events.out.tfevents.*"))
