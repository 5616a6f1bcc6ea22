"""``train``: fit the configured model with Lightning, score it on the test split, write ``metrics.json``.

A run that did not finish never ends as if it had: a stop signal during the fit writes the step's checkpoint and
raises :class:`~selfmodel.training.interrupt.TrainingInterrupted` (the entry points exit with 128 + the
signal's number); the same command resumes from ``checkpoints/last.ckpt``. A finished run run again does nothing.
"""

from __future__ import annotations

import signal
from pathlib import Path
from typing import Any

import lightning as L
from hydra.utils import instantiate
from lightning.pytorch.utilities.exceptions import SIGTERMException
from omegaconf import DictConfig, OmegaConf

from selfmodel.base.atomic import named
from selfmodel.base.builders import build_datamodule
from selfmodel.run.common import run_folder, score_and_finish
from selfmodel.run.folder import same_run_config, write_run_config
from selfmodel.training.callbacks import ConfigInCheckpoint, FiniteGuard, build_callbacks
from selfmodel.training.checkpoint_writing import AtomicCheckpointIO
from selfmodel.training.checkpoints import check_resumable, check_same_data, load_checkpoint
from selfmodel.training.history import RunHistory, keep_csv_history, resume_warnings_explained
from selfmodel.training.interrupt import StopOnSignal, TrainingInterrupted
from selfmodel.training.lightning_data import TrainingData
from selfmodel.training.loggers import build_loggers, finish_loggers


def train(cfg: DictConfig) -> dict[str, Any]:
    """Fit the configured model, score it on the test split and write ``metrics.json`` (a finished run: its
    metrics, with nothing run or written)."""
    with run_folder(cfg, "train") as run:  # the whole config (and the tasks' settings) before any work
        if run.finished is not None:
            return run.finished
        return _train(cfg, run.out_dir, run.kind, run.started)


def _train(cfg: DictConfig, out_dir: Path, kind, started: float) -> dict[str, Any]:
    last = out_dir / "checkpoints" / "last.ckpt"
    # An interrupted run of the same config in the same folder resumes from its checkpoint.
    resume = cfg.get("ckpt_path")
    if resume is None and last.is_file() and same_run_config(cfg, out_dir):
        resume = str(last)
    resolved = OmegaConf.to_container(cfg, resolve=True)
    L.seed_everything(cfg.seed, workers=True)
    dm = build_datamodule(cfg)
    fingerprint = dm.fingerprint()
    saved = None
    if resume is not None:
        saved = load_checkpoint(resume, cfg.model.kind)
        if kind.bound_to_data:  # before any frame is rendered
            check_same_data(saved, fingerprint, resolved["data"], resume, bool(cfg.get("ckpt_on_damaged")),
                            "trained")
    dm.setup()
    module = kind.build(cfg, dm)
    loggers = build_loggers(cfg.get("logger"))
    clock = RunHistory()  # total fit time over resumes; logs flushed with each checkpoint
    callbacks = [
        StopOnSignal(last),  # a stop signal: the step's checkpoint, then an unfinished run
        ConfigInCheckpoint(cfg.model.kind, resolved, fingerprint),
        FiniteGuard(),  # stop at the first non-finite loss or parameter
        clock,
        *build_callbacks(
            cfg.get("callbacks"), with_logger=bool(loggers),
            progress_bar=bool(cfg.trainer.get("enable_progress_bar", True)),
        ),
    ]
    trainer: L.Trainer = instantiate(
        cfg.trainer, logger=loggers or False, callbacks=callbacks, default_root_dir=str(out_dir),
        plugins=[AtomicCheckpointIO()],  # whole checkpoints, a failure naming its file
    )
    if saved is not None:
        check_resumable(module, saved, resume)
        keep_csv_history(loggers, int(saved.get("global_step", 0)))  # the whole CSV history, not the last part
        print(f"resumed from step {int(saved.get('global_step', 0))} ({resume})")
    write_run_config(cfg, out_dir)  # written only once the run is built (and Hydra's .hydra/ record)
    with resume_warnings_explained():  # Lightning's resume warnings as one line each, or none
        try:
            trainer.fit(module, datamodule=TrainingData(dm), ckpt_path=resume)
        except SIGTERMException:  # Lightning's own SIGTERM path (exit code 0): never a finished run
            raise TrainingInterrupted(signal.SIGTERM, trainer.global_step, trainer.max_steps,
                                      last if last.is_file() else None) from None
        except OSError as err:  # a log or checkpoint write without a file name: the run folder
            raise (named(err, out_dir) if err.filename is None else err) from err
    trainer.save_checkpoint(last)
    metrics = {"time/fit_s": clock.total(), "train/steps": trainer.global_step}
    return score_and_finish(kind, module, dm, out_dir, cfg, metrics, started,
                            lambda final: finish_loggers(loggers, final))
