"""``evaluate``: score a trained checkpoint, or a training-free model such as a denoiser, on the test split and
write ``metrics.json``, without importing Lightning (a third of the command's start-up).

A kind whose model scores without its training module (:attr:`selfmodel.model_kinds.ModelKind.scorer`, the
segmenter's network) is built from the checkpoint before any data is made, so a checkpoint that does not fit the
config is refused before the folder is read or rendered. A self-model's checkpoint is scored only on the robot,
joints, camera and kind of data it was trained on (:func:`selfmodel.training.checkpoints.check_same_data`,
before any frame is rendered; ``ckpt_on_damaged=true`` allows a damaged variant of its arm). A finished scoring
run run again does nothing.
"""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig, OmegaConf

from selfmodel.base.builders import build_datamodule
from selfmodel.run.common import run_folder, score_and_finish, seed_everything
from selfmodel.run.folder import write_run_config
from selfmodel.training.checkpoints import check_same_data, load_checkpoint
from selfmodel.training.loggers import evaluation_loggers


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """Score a trained checkpoint (or a training-free model such as a denoiser) and write ``metrics.json``."""
    with run_folder(cfg, "evaluate") as run:  # the whole config before any work
        if run.finished is not None:
            return run.finished
        kind, out_dir = run.kind, run.out_dir
        seed_everything(cfg.seed)
        ckpt = model = None
        if kind.trainable:  # the config check has made sure that ckpt_path is given
            ckpt = load_checkpoint(cfg.ckpt_path, cfg.model.kind)
            if kind.scorer is not None:
                model = kind.scorer(cfg, ckpt)
        dm = build_datamodule(cfg)
        if ckpt is not None and kind.bound_to_data:
            check_same_data(ckpt, dm.fingerprint(), OmegaConf.to_container(cfg.data, resolve=True), cfg.ckpt_path,
                            bool(cfg.get("ckpt_on_damaged")))
        dm.setup()
        if model is None:
            model = kind.build(cfg, dm, trained=ckpt) if ckpt is not None else kind.build(cfg, dm)
        finish_loggers = evaluation_loggers(cfg.get("logger"))
        write_run_config(cfg, out_dir)  # written only once the run is built (and Hydra's .hydra/ record)
        return score_and_finish(kind, model, dm, out_dir, cfg, {}, run.started, finish_loggers)
