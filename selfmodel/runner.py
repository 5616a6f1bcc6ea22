"""What train.py and evaluate.py run: build the parts from a composed config, fit, score, write results.

Each model kind (``model.kind``) supplies how to build its LightningModule and how to score it; everything
else (seeding, the datamodule, loggers, checkpoints, ``metrics.json``) is shared here.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import lightning as L
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from selfmodel import run_folder
from selfmodel.checkpoint_match import check_resumable
from selfmodel.config_check import check_config
from selfmodel.guards import FiniteGuard, check_finite_state
from selfmodel.kinds import KINDS, get_kind
from selfmodel.loggers import build_loggers, finish_loggers
from selfmodel.training_history import RunHistory, keep_csv_history, resume_warnings_explained

CHECKPOINT_KEY = "selfmodel"


class ConfigInCheckpoint(L.Callback):
    """Stores the model kind and the resolved config in every checkpoint, so a checkpoint rebuilds itself."""

    def __init__(self, kind: str, config: dict) -> None:
        self.kind, self.config = kind, config

    def on_save_checkpoint(self, trainer, pl_module, checkpoint: dict) -> None:
        checkpoint[CHECKPOINT_KEY] = {"kind": self.kind, "config": self.config}


def instantiate_optional(node):
    """Instantiate a config node, or None when the node is absent or names no ``_target_``."""
    if node is None or "_target_" not in node:
        return None
    return instantiate(node)


def build_datamodule(cfg: DictConfig):
    """The datamodule with its background and noise objects instantiated."""
    background = instantiate_optional(cfg.get("background"))
    noise = instantiate_optional(cfg.get("noise"))
    return instantiate(cfg.data, background=background, noise=noise)


def same_run_config(cfg: DictConfig, out_dir: Path) -> bool:
    """True when ``out_dir`` holds a run of exactly ``cfg``, by content (see ``selfmodel.run_folder``)."""
    return run_folder.same_run(cfg, out_dir)


def apply_threads(cfg: DictConfig) -> None:
    n = cfg.get("num_threads")
    if n is not None:
        if int(n) < 1:
            raise ValueError(f"num_threads must be >= 1 or null, got {n}")
        torch.set_num_threads(int(n))


def load_checkpoint(path: str | Path, kind: str) -> dict:
    """Load a checkpoint and check that it was written for ``kind``; one clear error otherwise."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # noqa: BLE001 - any unpickling failure means the same thing to the user
        raise ValueError(f"checkpoint {path} cannot be read ({type(err).__name__}: {err})") from err
    meta = ckpt.get(CHECKPOINT_KEY) if isinstance(ckpt, dict) else None
    if meta is None:
        raise ValueError(f"checkpoint {path} was not written by this project (no '{CHECKPOINT_KEY}' entry)")
    if meta["kind"] != kind:
        raise ValueError(f"checkpoint {path} holds a '{meta['kind']}' model, but model={kind} was asked for")
    check_finite_state(ckpt.get("state_dict", {}), f"checkpoint {path}")  # issue 14: no NaN model is scored
    return ckpt


def _finish(metrics: dict[str, Any], out_dir: Path, started: float) -> dict[str, Any]:
    return run_folder.write_metrics(metrics, out_dir, started)  # issue 14: strict JSON, null + reason for NaN


def train(cfg: DictConfig) -> dict[str, Any]:
    """Fit the configured model, score it on the test split and write ``metrics.json``."""
    started = time.time()
    out_dir = Path(cfg.paths.output_dir)
    ckpt_dir = out_dir / "checkpoints"
    check_config(cfg, "train")  # issue 14: the whole config (and the tasks' settings) before any work
    run_folder.claim(cfg, out_dir)  # issue 14: never into a folder holding another config's results
    # An interrupted run of the same config in the same folder (a sweep re-run) resumes from its checkpoint.
    interrupted = ckpt_dir / "last.ckpt"
    resume = cfg.get("ckpt_path")
    if resume is None and interrupted.is_file() and same_run_config(cfg, out_dir):
        resume = str(interrupted)
    resolved = OmegaConf.to_container(cfg, resolve=True)
    kind = get_kind(cfg.model.kind)
    apply_threads(cfg)
    L.seed_everything(cfg.seed, workers=True)
    if not kind.trainable:
        raise ValueError(
            f"model={cfg.model.kind} has nothing to train; use evaluate.py model={cfg.model.kind}"
        )
    dm = build_datamodule(cfg)
    dm.setup()
    module = kind.build(cfg, dm)
    loggers = build_loggers(cfg.get("logger"))
    clock = RunHistory()  # issue 14: total fit time over resumes, logs flushed with each checkpoint
    callbacks = [
        ConfigInCheckpoint(cfg.model.kind, resolved),
        FiniteGuard(),  # issue 14: stop at the first non-finite loss or parameter
        clock,
        L.pytorch.callbacks.ModelCheckpoint(
            dirpath=ckpt_dir, save_last=True, save_top_k=0, every_n_train_steps=500
        ),
    ]
    if loggers:
        callbacks.append(L.pytorch.callbacks.LearningRateMonitor(logging_interval="step"))
    trainer: L.Trainer = instantiate(
        cfg.trainer, logger=loggers or False, callbacks=callbacks, default_root_dir=str(out_dir)
    )
    if resume is not None:
        saved = load_checkpoint(resume, cfg.model.kind)
        check_resumable(module, saved, resume)
        keep_csv_history(loggers, int(saved.get("global_step", 0)))  # issue 14: the whole CSV history
    run_folder.write_run_config(cfg, out_dir)  # issue 14: written only once the run is built (+ .hydra/)
    with resume_warnings_explained():  # issue 14: Lightning's resume warnings as one line each, or none
        trainer.fit(module, datamodule=dm, ckpt_path=resume)
    trainer.save_checkpoint(ckpt_dir / "last.ckpt")
    metrics = {"time/fit_s": clock.total(), "train/steps": trainer.global_step}
    metrics.update(kind.evaluate(module, dm, out_dir, cfg))
    finish_loggers(loggers, metrics)
    return _finish(metrics, out_dir, started)


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """Score a trained checkpoint (or a training-free model such as a denoiser) and write ``metrics.json``."""
    started = time.time()
    out_dir = Path(cfg.paths.output_dir)
    check_config(cfg, "evaluate")  # issue 14: the whole config before any work
    run_folder.claim(cfg, out_dir)  # issue 14: never into a folder holding another config's results
    kind = get_kind(cfg.model.kind)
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
    run_folder.write_run_config(cfg, out_dir)  # issue 14: written only once the run is built (+ .hydra/)
    metrics = kind.evaluate(module, dm, out_dir, cfg)
    finish_loggers(loggers, metrics)
    return _finish(metrics, out_dir, started)


__all__ = ["KINDS", "build_datamodule", "evaluate", "load_checkpoint", "train"]
