"""The self-model and the segmenter of a recording helping each other: segment -> fit -> re-segment.

When the training frames come in recordings (``datamodule.recordings("train")``) and the pipeline's segmenter
segments whole recordings (``segment=recording``), the masks the self-model learns from are made before its
first step, one recording at a time (:func:`segment_training_recordings`; the frame-by-frame pipeline cannot
make them). Then, at the shares of the training budget listed in ``model.module.recording_rounds``, the
self-model renders its silhouette for every training frame's joint angles and the recordings are segmented
again with those silhouettes as the segmenter's prior: a self-model fitted to rough masks already knows where
the arm is for each pose (what is not explained by the joint angles, a static cable, a passing object, is not
in its silhouette), and the segmenter, told so, finds the arm's exact pixels. Each round's masks replace the
ones the self-model learns from; their IoU against the data's own masks (for scoring only, when the data has
them) is reported per round.

Example:
    >>> rounds = RecordingRounds([0.4, 0.7])
    >>> rounds.due(0.1), rounds.due(0.45), rounds.due(0.5), rounds.due(0.9)
    (False, True, False, True)
"""

from __future__ import annotations

import torch

from selfmodel.metrics.mask import mask_iou


class RecordingRounds:
    """When the loop re-segments: at each share of the training budget in ``at`` (increasing, in (0, 1))."""

    def __init__(self, at: list[float] | tuple[float, ...] | None) -> None:
        at = [float(a) for a in (at or [])]
        if any(not 0.0 < a < 1.0 for a in at) or at != sorted(at):
            raise ValueError(f"model.module.recording_rounds must be increasing shares in (0, 1), got {at}")
        self.at, self.done = at, 0

    def due(self, progress: float) -> bool:
        """Whether a round is due at ``progress`` (the share of the budget spent); each share fires once."""
        if self.done < len(self.at) and progress >= self.at[self.done]:
            while self.done < len(self.at) and progress >= self.at[self.done]:
                self.done += 1
            return True
        return False


@torch.no_grad()
def training_frames(datamodule) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Every training frame of epoch 0 in index order: images (N, 3, H, W), joint angles (N, J), indices (N,)."""
    images, qs, index = [], [], []
    for batch in datamodule.loader("train", batch_size=128):
        images.append(batch["image"])
        qs.append(batch["q"])
        index.append(torch.as_tensor(batch["index"]).long())
    return torch.cat(images), torch.cat(qs), torch.cat(index)


@torch.no_grad()
def segment_training_recordings(module, datamodule, with_prior: bool) -> float | None:
    """Segment every training recording with ``module.pipeline`` (with the self-model's silhouettes as the prior
    when ``with_prior``) and keep the masks as the frames' training masks (``module.train_masks``). Returns the
    masks' IoU against the data's own masks, or None when it has none."""
    ids = datamodule.recordings("train")
    images, q, index = training_frames(datamodule)
    ids_t = torch.as_tensor(ids).long()[index]
    images = images.to(module.device)

    def silhouettes(rows: torch.Tensor) -> torch.Tensor:
        return module.silhouettes_of_poses(q[rows].to(module.device)).cpu()

    was_training = module.training
    module.eval()
    try:
        masks = module.pipeline.segment_recordings(images, ids_t, silhouettes if with_prior else None)
    finally:
        module.train(was_training)
    for k in range(len(index)):
        module.train_masks.put(int(index[k]), masks[k])
    truth = datamodule.split_truth("train")[1][index]
    return float(mask_iou(masks, truth)) if truth.numel() else None


def uses_recordings(module, datamodule) -> bool:
    """Whether the loop applies: a frozen pipeline that segments recordings, and training frames that have them."""
    if getattr(module, "train_pipeline", False) or not module.pipeline.segments_recordings:
        return False
    recordings = getattr(datamodule, "recordings", None)
    return recordings is not None and recordings("train") is not None


__all__ = ["RecordingRounds", "segment_training_recordings", "training_frames", "uses_recordings"]
