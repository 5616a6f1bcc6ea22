"""``evaluate``: score a trained checkpoint, or a training-free model such as a denoiser, on the test split and
write ``metrics.json``, without importing Lightning (a third of the command's start-up).

A kind whose model scores without its training module (:attr:`selfmodel.model_kinds.ModelKind.scorer`, the
segmenter's network) is built from the checkpoint before any data is made, so a checkpoint that does not fit the
config is refused before the folder is read or rendered.
"""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig

from selfmodel.base.builders import build_datamodule
from selfmodel.run.common import score_and_finish, seed_everything, start
from selfmodel.run.folder import write_run_config
from selfmodel.training.checkpoints import load_checkpoint
from selfmodel.training.loggers import evaluation_loggers


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """Score a trained checkpoint (or a training-free model such as a denoiser) and write ``metrics.json``."""
    started, out_dir, kind = start(cfg, "evaluate")  # the whole config before any work
    seed_everything(cfg.seed)
    ckpt = model = None
    if kind.trainable:  # the config check has made sure that ckpt_path is given
        ckpt = load_checkpoint(cfg.ckpt_path, cfg.model.kind)
        if kind.scorer is not None:
            model = kind.scorer(cfg, ckpt)
    dm = build_datamodule(cfg)
    dm.setup()
    if model is None:
        model = kind.build(cfg, dm, trained=ckpt) if ckpt is not None else kind.build(cfg, dm)
    finish_loggers = evaluation_loggers(cfg.get("logger"))
    write_run_config(cfg, out_dir)  # written only once the run is built (and Hydra's .hydra/ record)
    return score_and_finish(kind, model, dm, out_dir, cfg, {}, started, finish_loggers)
