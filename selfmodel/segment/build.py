"""How the runner builds the learned segmenter (``model=segmenter``, see ``selfmodel.model_kinds``)."""

from __future__ import annotations

from hydra.utils import instantiate

from selfmodel.base.finite import guard_stage
from selfmodel.segment.learned import check_against_checkpoint
from selfmodel.segment.module import SegmenterModule


def build_segmenter(cfg, datamodule, trained: dict | None = None) -> SegmenterModule:
    """The :class:`SegmenterModule` of ``cfg.model.module``; weights from ``trained`` (a checkpoint) if given.

    For training (``trained`` is None) with ``cfg.model.train_denoise`` set (true, or the fraction of samples),
    the module learns on (that share of) its inputs after the denoiser the held-out grid uses
    (``cfg.model.evaluation.denoise``, else the run's ``denoise``), as in the pipeline, where ``denoise=auto``
    runs before the segmenter.

    Raises ValueError when the network wants a motion cue the data does not provide.
    """
    module: SegmenterModule = instantiate(cfg.model.module)
    if not isinstance(module, SegmenterModule):
        raise ValueError(f"model.module must build a SegmenterModule, got {type(module).__name__}")
    if module.uses_reference and not getattr(datamodule, "motion_cue", False):
        raise ValueError("model.motion_cue needs reference frames: set data.motion_cue=true")
    if trained is None and module.hparams.get("recording_cue") and not getattr(datamodule, "recording_cue", False):
        raise ValueError("model.recording_cue needs the recordings' background plates: set data.recording_cue=true")
    if trained is not None:
        check_against_checkpoint(cfg, trained)  # the same one-line refusals as scoring's
        module.load_state_dict(trained["state_dict"])
    elif train_denoise_fraction(cfg) > 0:
        denoiser = guard_stage(training_denoiser(cfg), "denoiser")
        module.set_input_denoiser(denoiser, train_denoise_fraction(cfg))
    return module


def train_denoise_fraction(cfg) -> float:
    """``cfg.model.train_denoise`` as the share of training samples denoised: false/0 none, true/1 all, a
    float in between that share (drawn per sample)."""
    value = cfg.model.get("train_denoise")
    try:
        fraction = float(value) if value is not None else 0.0
    except (TypeError, ValueError):
        fraction = float("nan")
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"model.train_denoise must be a bool or a fraction in [0, 1], got {value}")
    return fraction


def training_denoiser(cfg):
    """The denoiser whose outputs the segmenter trains on (see :func:`build_segmenter`)."""
    evaluation = cfg.model.get("evaluation") or {}
    node = evaluation.get("denoise") if evaluation.get("denoise") is not None else cfg.get("denoise")
    if node is None:
        raise ValueError("model.train_denoise is set but no denoiser is configured (model.evaluation.denoise)")
    return instantiate(node)
