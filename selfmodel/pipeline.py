"""The image-to-mask path in front of the self-model: an optional denoiser, then a segmenter.

The self-model never sees an image, only the mask this path makes of it: ``image -> denoiser -> segmenter ->
mask`` (the denoiser from ``denoise=``, the segmenter from ``segment=``; FFKSM's colour threshold when none is
configured). Both stages are ``nn.Module``s on (B, 3, H, W) images in [0, 1], so a denoiser can be tuned by
gradient through the segmenter against the self-model's loss (``model.module.train_pipeline``).

Example:
    >>> import torch
    >>> masks = MaskPipeline()(torch.ones(2, 3, 16, 16))  # a white image: no arm
    >>> masks.shape, float(masks.max()) < 0.5
    (torch.Size([2, 1, 16, 16]), True)
"""

from __future__ import annotations

import torch
from omegaconf import DictConfig
from torch import nn

from selfmodel.base.builders import instantiate_optional
from selfmodel.base.finite import all_finite, guard_stage
from selfmodel.segment.color import ColorThresholdSegmenter


class MaskPipeline(nn.Module):
    """The image-to-mask path in front of the self-model: denoiser, then segmenter.

    Both are optional; without a segmenter the ground-truth-free colour threshold is the caller's job.
    """

    def __init__(self, denoiser: nn.Module | None = None, segmenter: nn.Module | None = None) -> None:
        super().__init__()
        self.denoiser = denoiser if denoiser is not None else nn.Identity()
        if segmenter is None:
            segmenter = ColorThresholdSegmenter()
        self.segmenter = segmenter
        guard_stage(self.denoiser, "denoiser")  # a NaN out of a stage raises, naming the stage
        guard_stage(self.segmenter, "segmenter")

    @property
    def segments_recordings(self) -> bool:
        """Whether the segmenter segments whole recordings (:meth:`segment_recording`) better than frames."""
        return bool(getattr(self.segmenter, "segments_recordings", False))

    @torch.no_grad()
    def segment_recording(self, images: torch.Tensor, prior: torch.Tensor | None = None,
                          rounds: list | None = None, chunk: int = 64) -> torch.Tensor:
        """Masks (N, 1, H, W) of the frames (N, 3, H, W) of one recording, in time order: each frame through the
        denoiser, then the recording through the segmenter's ``segment_recording`` (a segmenter of frames:
        frame by frame). ``prior`` (N, 1, H, W): the self-model's silhouettes; ``rounds``: every pass's masks."""
        if not all_finite(images):
            raise ValueError("input images contain NaN or infinite values; expected finite values in [0, 1]")
        den = torch.cat([self.denoiser(images[i : i + chunk]) for i in range(0, len(images), chunk)])
        if self.segments_recordings:
            return self.segmenter.segment_recording(den.clamp(0, 1), prior=prior, rounds=rounds)
        return torch.cat([self.segmenter(den[i : i + chunk]) for i in range(0, len(den), chunk)])

    @torch.no_grad()
    def segment_recordings(self, images: torch.Tensor, recording: torch.Tensor, prior=None) -> torch.Tensor:
        """Masks (N, 1, H, W) of frames (N, 3, H, W) from several recordings, each recording (``recording``: (N,)
        ids, its frames in time order) segmented as a whole by :meth:`segment_recording`. ``prior``: None, or
        ``prior(rows) -> (len(rows), 1, H, W)``, the prior silhouettes of the frames at ``rows``."""
        masks = torch.zeros(len(images), 1, *images.shape[2:])
        for r in torch.unique(recording).tolist():
            rows = torch.nonzero(recording == r).flatten()
            masks[rows] = self.segment_recording(images[rows], prior=None if prior is None else prior(rows)).cpu()
        return masks

    def forward(self, image: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        if not all_finite(image):
            raise ValueError("input images contain NaN or infinite values; expected finite values in [0, 1]")
        den = self.denoiser(image)
        ref = self.denoiser(reference) if reference is not None else None
        return self.segmenter(den, reference=ref)


def build_pipeline(cfg: DictConfig) -> MaskPipeline:
    """The pipeline of a composed config: its ``denoise`` and ``segment`` nodes (either may be absent)."""
    denoiser = instantiate_optional(cfg.get("denoise"))
    segmenter = instantiate_optional(cfg.get("segment"))
    return MaskPipeline(denoiser=denoiser, segmenter=segmenter)
