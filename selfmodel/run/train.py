"""``train``: fit the configured model with Lightning, score it on the test split, write ``metrics.json``."""

from __future__ import annotations

from typing import Any

import lightning as L
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from selfmodel.base.builders import build_datamodule
from selfmodel.run.common import score_and_finish, start
from selfmodel.run.folder import same_run_config, write_run_config
from selfmodel.training.callbacks import ConfigInCheckpoint, FiniteGuard, build_callbacks
from selfmodel.training.checkpoints import check_resumable, load_checkpoint
from selfmodel.training.history import RunHistory, keep_csv_history, resume_warnings_explained
from selfmodel.training.lightning_data import TrainingData
from selfmodel.training.loggers import build_loggers, finish_loggers


def train(cfg: DictConfig) -> dict[str, Any]:
    """Fit the configured model, score it on the test split and write ``metrics.json``."""
    started, out_dir, kind = start(cfg, "train")  # the whole config (and the tasks' settings) before any work
    ckpt_dir = out_dir / "checkpoints"
    # An interrupted run of the same config in the same folder (a sweep re-run) resumes from its checkpoint.
    interrupted = ckpt_dir / "last.ckpt"
    resume = cfg.get("ckpt_path")
    if resume is None and interrupted.is_file() and same_run_config(cfg, out_dir):
        resume = str(interrupted)
    resolved = OmegaConf.to_container(cfg, resolve=True)
    L.seed_everything(cfg.seed, workers=True)
    dm = build_datamodule(cfg)
    dm.setup()
    module = kind.build(cfg, dm)
    loggers = build_loggers(cfg.get("logger"))
    clock = RunHistory()  # total fit time over resumes; logs flushed with each checkpoint
    callbacks = [
        ConfigInCheckpoint(cfg.model.kind, resolved),
        FiniteGuard(),  # stop at the first non-finite loss or parameter
        clock,
        *build_callbacks(
            cfg.get("callbacks"), with_logger=bool(loggers),
            progress_bar=bool(cfg.trainer.get("enable_progress_bar", True)),
        ),
    ]
    trainer: L.Trainer = instantiate(
        cfg.trainer, logger=loggers or False, callbacks=callbacks, default_root_dir=str(out_dir)
    )
    if resume is not None:
        saved = load_checkpoint(resume, cfg.model.kind)
        check_resumable(module, saved, resume)
        keep_csv_history(loggers, int(saved.get("global_step", 0)))  # the whole CSV history, not the last part
    write_run_config(cfg, out_dir)  # written only once the run is built (and Hydra's .hydra/ record)
    with resume_warnings_explained():  # Lightning's resume warnings as one line each, or none
        trainer.fit(module, datamodule=TrainingData(dm), ckpt_path=resume)
    trainer.save_checkpoint(ckpt_dir / "last.ckpt")
    metrics = {"time/fit_s": clock.total(), "train/steps": trainer.global_step}
    return score_and_finish(kind, module, dm, out_dir, cfg, metrics, started,
                            lambda final: finish_loggers(loggers, final))
