"""What train.py and evaluate.py run: ``train`` and ``evaluate``, from a composed config to ``metrics.json``.

The model kind (``model.kind``, see :mod:`selfmodel.model_kinds`) says how to build, check and score its model
and which downstream tasks follow; everything else (seeding, the datamodule, loggers, checkpoints, the run
folder) is shared here, built by :mod:`selfmodel.builders`, :mod:`selfmodel.checkpoints` and
:mod:`selfmodel.run_folder`.

Nothing silently wrong (issue 14, docs/safety.md): the whole config is checked before any work
(:mod:`selfmodel.config_check`); a folder holding another config's results is refused, and the run's record is
written only once the run is built, so a failing run leaves a folder as it found it; training stops at the first
non-finite loss or parameter (:class:`selfmodel.guards.FiniteGuard`); a resumed run keeps its whole CSV history
and reports its total fit time (:mod:`selfmodel.training_history`); ``metrics.json`` is strict JSON.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import lightning as L
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from selfmodel.builders import apply_threads, build_callbacks, build_datamodule
from selfmodel.checkpoints import ConfigInCheckpoint, check_resumable, load_checkpoint
from selfmodel.config_check import check_config
from selfmodel.guards import FiniteGuard
from selfmodel.loggers import build_loggers, finish_loggers
from selfmodel.model_kinds import model_kind
from selfmodel.run_folder import claim, same_run_config, write_metrics, write_run_config
from selfmodel.training_history import RunHistory, keep_csv_history, resume_warnings_explained


def train(cfg: DictConfig) -> dict[str, Any]:
    """Fit the configured model, score it on the test split and write ``metrics.json``."""
    started = time.time()
    out_dir = Path(cfg.paths.output_dir)
    ckpt_dir = out_dir / "checkpoints"
    check_config(cfg, "train")  # the whole config (and the tasks' settings) before any work
    claim(cfg, out_dir)  # never into a folder holding another config's results
    # An interrupted run of the same config in the same folder (a sweep re-run) resumes from its checkpoint.
    interrupted = ckpt_dir / "last.ckpt"
    resume = cfg.get("ckpt_path")
    if resume is None and interrupted.is_file() and same_run_config(cfg, out_dir):
        resume = str(interrupted)
    resolved = OmegaConf.to_container(cfg, resolve=True)
    kind = model_kind(cfg.model.kind)
    apply_threads(cfg)
    L.seed_everything(cfg.seed, workers=True)
    if not kind.trainable:
        raise ValueError(
            f"model={cfg.model.kind} has nothing to train; use evaluate.py model={cfg.model.kind}"
        )
    kind.check(cfg)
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
        trainer.fit(module, datamodule=dm, ckpt_path=resume)
    trainer.save_checkpoint(ckpt_dir / "last.ckpt")
    metrics = {"time/fit_s": clock.total(), "train/steps": trainer.global_step}
    scoring = time.time()
    metrics.update(kind.evaluate(module, dm, out_dir, cfg))
    metrics["time/score_s"] = time.time() - scoring  # the test split's scores, before the tasks
    metrics.update(kind.tasks(module, dm, out_dir, cfg))
    finish_loggers(loggers, metrics)
    return write_metrics(metrics, out_dir, started)


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """Score a trained checkpoint (or a training-free model such as a denoiser) and write ``metrics.json``."""
    started = time.time()
    out_dir = Path(cfg.paths.output_dir)
    check_config(cfg, "evaluate")  # the whole config before any work
    claim(cfg, out_dir)  # never into a folder holding another config's results
    kind = model_kind(cfg.model.kind)
    apply_threads(cfg)
    L.seed_everything(cfg.seed, workers=True)
    dm = build_datamodule(cfg)
    dm.setup()
    if kind.trainable:
        if cfg.get("ckpt_path") is None:
            raise ValueError(
                f"evaluate.py model={cfg.model.kind} needs ckpt_path=PATH (a checkpoint from train.py)"
            )
        ckpt = load_checkpoint(cfg.ckpt_path, cfg.model.kind)
        module = kind.build(cfg, dm, trained=ckpt)
    else:
        module = kind.build(cfg, dm)
    loggers = build_loggers(cfg.get("logger"))
    write_run_config(cfg, out_dir)  # written only once the run is built (and Hydra's .hydra/ record)
    scoring = time.time()
    metrics = kind.evaluate(module, dm, out_dir, cfg)
    metrics["time/score_s"] = time.time() - scoring
    metrics.update(kind.tasks(module, dm, out_dir, cfg))
    finish_loggers(loggers, metrics)
    return write_metrics(metrics, out_dir, started)


__all__ = ["evaluate", "train"]
