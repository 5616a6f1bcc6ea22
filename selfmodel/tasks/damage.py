"""Damage, as FFKSM does it: a self-model trained on the intact arm watches the damaged one.

(a) Detection. The self-model's error on what the camera sees (its silhouette against the pipeline's mask)
rises when the body changes. The alarm compares the mean error over the last ``window`` frames with a threshold
calibrated on held-out intact frames: mean + k * std of the calibration frames' sliding-window means (no
independence or normality assumption about consecutive frames is needed that way). Reported: the detection
delay (damaged frames seen until the first alarm, 1 = at once) and the false-alarm rate (share of all-intact
windows of an intact stream that alarm).

(b) Recovery. Copies of the model are fine-tuned on the first 10 / 100 / 1,000 frames of the damaged arm with
the module's own ``training_step`` (a Lightning Trainer, ``max_steps``), and scored by mask MSE against the
simulator's clean ground truth on damaged test frames; beside them the nearest-neighbour baseline that answers
with the closest of the same new frames' masks (in joint space).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import lightning as L
import torch
from torch.utils.data import DataLoader, Dataset

from selfmodel.data.dataset import EpochSampler
from selfmodel.metrics.mask import mask_mse


def _check_int(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    return value


# -- detection -----------------------------------------------------------------------------------------------
def per_frame_error(pred: torch.Tensor, masks: torch.Tensor, metric: str = "mse") -> torch.Tensor:
    """(B,) error of silhouettes (B, 1, H, W) against masks: ``mse``, or ``iou`` (1 - IoU at 0.5, which does not
    shrink when damage removes robot pixels, as the MSE of a blurry model can)."""
    if metric == "mse":
        return mask_mse(pred, masks)
    if metric == "iou":
        p, m = (pred > 0.5).flatten(1), (masks > 0.5).flatten(1)
        union = (p | m).sum(1).float()
        return torch.where(union > 0, 1.0 - (p & m).sum(1).float() / union.clamp_min(1), torch.zeros_like(union))
    raise ValueError(f"detection metric must be 'mse' or 'iou', got {metric!r}")


@torch.no_grad()
def frame_errors(model, loader, limit: int | None = None, metric: str = "mse") -> torch.Tensor:
    """Per-frame error (N,) of ``model.render_images(q)`` against ``model.pipeline``'s mask of each image
    (``per_frame_error``): what the robot itself can measure, with no ground truth."""
    out, seen = [], 0
    for batch in loader:
        if limit is not None and seen >= limit:
            break
        masks = model.pipeline(batch["image"], batch.get("reference")).float()
        out.append(per_frame_error(model.render_images(batch["q"]), masks, metric))
        seen += len(batch["q"])
    errors = torch.cat(out) if out else torch.zeros(0)
    return errors[:limit] if limit is not None else errors


def window_means(errors: torch.Tensor, window: int) -> torch.Tensor:
    """Sliding means (N - window + 1,) of ``errors`` (N,); entry t covers frames t .. t + window - 1."""
    _check_int("window", window, 1)
    if len(errors) < window:
        raise ValueError(f"need at least window={window} frames, got {len(errors)}")
    return errors.unfold(0, window, 1).mean(dim=1)


def calibrate_threshold(errors: torch.Tensor, k: float = 3.0, window: int = 1) -> float:
    """Alarm threshold from intact frames' errors (N,): mean + k * std of their sliding-window means."""
    if not (isinstance(k, (int, float)) and math.isfinite(k) and k >= 0):
        raise ValueError(f"k must be a finite number >= 0, got {k!r}")
    means = window_means(errors, window)
    if len(means) < 2:
        raise ValueError(f"calibration needs at least window + 1 = {window + 1} frames, got {len(errors)}")
    return float(means.mean() + k * means.std())


def detect_stream(intact: torch.Tensor, damaged: torch.Tensor, threshold: float, window: int = 1) -> dict:
    """Run the alarm over an intact stream (N_i,) followed by a damaged one (N_d,) of per-frame errors.

    Returns ``alarms`` (N_i + N_d - window + 1,) bool (entry t: the window ending at frame t + window - 1),
    ``false_alarm_rate`` over the windows made only of intact frames, ``delay_frames`` (damaged frames seen
    when the first alarm rings on a window ending on a damaged frame, or None when it never does) and
    ``detected``.
    """
    if len(intact) < window:
        raise ValueError(f"the intact stream needs at least window={window} frames, got {len(intact)}")
    alarms = window_means(torch.cat([intact, damaged]), window) > threshold
    n_clean = len(intact) - window + 1
    after = torch.nonzero(alarms[n_clean:]).flatten()
    delay = int(after[0]) + 1 if len(after) else None
    return {
        "alarms": alarms,
        "false_alarm_rate": float(alarms[:n_clean].float().mean()),
        "delay_frames": delay,
        "detected": delay is not None,
    }


def detect_damage(model, calibration, intact_stream, damaged_stream, k: float = 3.0, window: int = 4,
                  metric: str = "mse") -> dict:
    """Detection end to end from three loaders (intact held-out frames to calibrate on, then an intact and a
    damaged stream); ``detect_stream``'s outputs plus ``threshold`` and the three error arrays."""
    cal = frame_errors(model, calibration, metric=metric)
    intact = frame_errors(model, intact_stream, metric=metric)
    damaged = frame_errors(model, damaged_stream, metric=metric)
    threshold = calibrate_threshold(cal, k, window)
    out = detect_stream(intact, damaged, threshold, window)
    out.update(threshold=threshold, calibration_errors=cal, intact_errors=intact, damaged_errors=damaged)
    return out


# -- recovery ------------------------------------------------------------------------------------------------
def copy_ffksm(model):
    """A fresh FFKSMModule with ``model``'s hyper-parameters, pipeline and weights (not attached to a Trainer)."""
    import copy

    fresh = type(model)(**dict(model.hparams), pipeline=copy.deepcopy(model.pipeline))
    fresh.load_state_dict(model.state_dict())
    return fresh


def fine_tune(
    model,
    dataset: Dataset,
    n_frames: int,
    max_steps: int = 200,
    batch_size: int = 32,
    lr: float = 1e-3,
    lr_final: float = 1e-4,
    seed: int = 0,
):
    """Fine-tune a copy of ``model`` on the first ``n_frames`` samples of ``dataset``.

    The copy trains with its own ``training_step`` through a Lightning Trainer for ``max_steps`` steps, without
    the centre-crop warm-up (it already knows a body), its learning rate decaying from ``lr`` to ``lr_final``.
    Returns (tuned model in eval mode, wall seconds of the fit).
    """
    _check_int("n_frames", n_frames, 1)
    _check_int("max_steps", max_steps, 1)
    _check_int("batch_size", batch_size, 1)
    if n_frames > len(dataset):
        raise ValueError(f"n_frames={n_frames} exceeds the {len(dataset)} damaged frames available")
    tuned = copy_ffksm(model)
    tuned.hparams.update(warmup_steps=0, lr=float(lr), lr_final=float(lr_final), decay_steps=max_steps, seed=seed)
    loader = DataLoader(dataset, batch_size=min(batch_size, n_frames),
                        sampler=EpochSampler(n_frames, shuffle=True, seed=seed), drop_last=True)
    trainer = L.Trainer(
        accelerator="cpu", devices=1, max_steps=max_steps, max_epochs=-1, logger=False,
        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
        num_sanity_val_steps=0, limit_val_batches=0,
    )
    tuned.train()
    if not tuned.train_pipeline:
        tuned.pipeline.eval()  # a frozen segmenter keeps its normalisation statistics
    started = time.perf_counter()
    trainer.fit(tuned, train_dataloaders=loader)
    seconds = time.perf_counter() - started
    return tuned.eval(), seconds


@torch.no_grad()
def ground_truth_errors(model, loader) -> torch.Tensor:
    """Per-frame mask MSE (N,) of the model's silhouettes against the ground truth of ``loader``: the links'
    whole silhouette (``body``, scenes) or, where nothing covers them, their mask."""
    return torch.cat([mask_mse(model.render_images(b["q"]), b.get("body", b["mask"])) for b in loader])


@torch.no_grad()
def nn_errors(pipeline, train_dataset: Dataset, n_frames: int, test_loader) -> torch.Tensor:
    """Nearest-neighbour baseline (N,): each test frame answered with the pipeline's mask of the closest (joint
    space) of the first ``n_frames`` samples of ``train_dataset``, scored against the ground truth."""
    frames = [train_dataset[i] for i in range(n_frames)]
    q = torch.stack([f["q"] for f in frames])
    masks = torch.cat([pipeline(f["image"][None], f["reference"][None] if "reference" in f else None)
                       for f in frames]).float()
    out = []
    for b in test_loader:
        idx = torch.cdist(b["q"], q).argmin(dim=1)
        out.append(mask_mse(masks[idx], b.get("body", b["mask"])))
    return torch.cat(out)


def recover(
    model,
    train_dataset: Dataset,
    test_loader,
    frames: Sequence[int] = (10, 100, 1000),
    max_steps: int = 200,
    batch_size: int = 32,
    lr: float = 1e-3,
    lr_final: float = 1e-4,
    seed: int = 0,
) -> dict:
    """The recovery curve: test MSE before and after fine-tuning on each count of new frames.

    Returns ``mse_before`` (float) and, per n in ``frames``, ``mse_after[n]``, ``recover_s[n]`` (fit wall
    seconds) and ``nn_mse[n]`` (the nearest-neighbour baseline on the same n frames).
    """
    if not frames:
        raise ValueError("frames must list at least one count of new frames, got none")
    model.eval()
    out = {"mse_before": float(ground_truth_errors(model, test_loader).mean()), "mse_after": {}, "recover_s": {},
           "nn_mse": {}}
    for n in frames:
        tuned, seconds = fine_tune(model, train_dataset, int(n), max_steps, batch_size, lr, lr_final, seed)
        out["mse_after"][int(n)] = float(ground_truth_errors(tuned, test_loader).mean())
        out["recover_s"][int(n)] = seconds
        out["nn_mse"][int(n)] = float(nn_errors(model.pipeline, train_dataset, int(n), test_loader).mean())
    return out
