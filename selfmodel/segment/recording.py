"""Segmenting a whole recording: the recording-cue network run in passes, each pass's masks making the next
pass's background plate cleaner, and the self-model's prediction as an optional prior.

A single frame of a cluttered room is ambiguous (a dark cable looks like a link); a recording is not: the room
stays while the arm moves. :class:`RecordingSegmenter` segments the frames of one recording (in time order):

1. pass 1: each frame with the plain background plate of its recording (:func:`~selfmodel.background.plate.
   background_plate` over every pixel: the arm is in it where it stays, near the shoulder);
2. pass k > 1: the plate again, leaving out the pixels the previous pass called arm (dilated by
   ``exclusion_px``), and the frame segmented against that cleaner plate;
3. with ``prior`` (the self-model's silhouettes for the frames' joint angles, e.g. after fitting it to the
   first masks): every pass also reads the prior;
4. with ``frame_share`` > 0, every pass's probability of arm is that share of a single-frame network's (the same
   for every pass) plus the rest of the recording network's: the two err in different places;
5. with ``adapt_steps`` > 0: a copy of the network fine-tuned on the first pass's confident pixels
   (:mod:`selfmodel.segment.adapt`) segments the recording once more, against the first pass's plate.

The network is a :class:`~selfmodel.segment.net.SegmenterNet` trained with the recording cue
(``model=segmenter_recording``), in inference form. Frames without a recording (single images, data that is
not in recordings) go to ``frames``, the single-frame segmenter (``segment=learned``'s shipped one by default:
the same masks as ``segment=learned``), or, with ``frames`` None, through the recording network with an empty
plate of support 0.

Example:
    >>> from selfmodel.segment.net import SegmenterNet
    >>> seg = RecordingSegmenter(SegmenterNet(pe_bands=2, width=4, motion="plate").eval(), passes=2)
    >>> seg.segment_recording(torch.rand(6, 3, 16, 16)).shape
    torch.Size([6, 1, 16, 16])
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from selfmodel.background.plate import background_plate
from selfmodel.segment.adapt import adapt_to_recording, confident_labels
from selfmodel.segment.inference import InferenceSegmenterNet
from selfmodel.segment.learned import DEFAULT_CHECKPOINT, LearnedSegmenter, load_segmenter_net
from selfmodel.segment.net import SegmenterNet, logits_to_mask

#: the shipped recording-cue segmenter (``segment=recording``'s ``ckpt_path: default``)
DEFAULT_RECORDING_CHECKPOINT = DEFAULT_CHECKPOINT.with_name("segmenter_recording.ckpt")
#: ``segment=recording``'s share of the single-frame segmenter's probability (docs/recordings.md measures it)
DEFAULT_FRAME_SHARE = 0.4


class RecordingSegmenter(nn.Module):
    """A recording-cue network as a segmenter of recordings (see the module docstring).

    Args:
        net: a trained :class:`SegmenterNet` with ``motion="plate"``.
        passes: segmentation passes (>= 1).
        window: frames each background plate is taken from; stride: frames in a row that share one plate.
        exclusion_px: a pass's masks are dilated by this before they are left out of the next plate.
        chunk: frames per network call.
        frames: the segmenter of frames without a recording (``forward(image) -> (B, 1, H, W)``), or None.
        adapt_steps: steps of fine-tuning on the recording's confident pixels (0: none); adapt_low,
            adapt_high: the probabilities of arm at or below / at or above which a pixel is a label; adapt_lr:
            the fine-tuning's learning rate.
        frame_net: a single-frame :class:`SegmenterNet` (no cue) whose probabilities blend in with
            ``frame_share`` in [0, 1) (0: the recording network alone).
    """

    default_passes = 1

    def __init__(self, net: SegmenterNet, passes: int = default_passes, window: int = 24, stride: int = 4,
                 exclusion_px: int = 3, chunk: int | None = 16, frames: nn.Module | None = None,
                 adapt_steps: int = 0, adapt_low: float = 0.1, adapt_high: float = 0.9,
                 adapt_lr: float = 3e-4, frame_net: SegmenterNet | None = None, frame_share: float = 0.0) -> None:
        super().__init__()
        self.frames = frames
        if net.motion != "plate":
            raise ValueError(f"a recording segmenter needs a network trained with the recording cue, this one has "
                             f"motion={net.motion!r}")
        for name, value, lo in (("passes", passes, 1), ("window", window, 1), ("stride", stride, 1),
                                ("exclusion_px", exclusion_px, 0), ("adapt_steps", adapt_steps, 0)):
            if isinstance(value, bool) or int(value) != value or value < lo:
                raise ValueError(f"segment.{name} must be an integer >= {lo}, got {value!r}")
        if not 0.0 <= adapt_low < adapt_high <= 1.0:
            raise ValueError(f"segment.adapt_low and segment.adapt_high must satisfy 0 <= low < high <= 1, got "
                             f"{adapt_low!r} and {adapt_high!r}")
        if isinstance(adapt_lr, bool) or not isinstance(adapt_lr, (int, float)) or not 0 < adapt_lr < 1:
            raise ValueError(f"segment.adapt_lr must be a number in (0, 1), got {adapt_lr!r}")
        if isinstance(frame_share, bool) or not isinstance(frame_share, (int, float)) or not 0 <= frame_share < 1:
            raise ValueError(f"segment.frame_share must be a number in [0, 1), got {frame_share!r}")
        if frame_share and (frame_net is None or frame_net.motion != "none"):
            raise ValueError("segment.frame_share > 0 needs a single-frame network (segment.frame_ckpt_path)")
        self.frame_share = float(frame_share)
        self.frame_net = InferenceSegmenterNet(frame_net.eval(), chunk) if self.frame_share else None
        self.net = InferenceSegmenterNet(net.eval(), chunk)
        self.trained = net  # the network itself, which adaptation copies and fine-tunes
        self.chunk = chunk
        self.adapt_steps, self.adapt_low, self.adapt_high = int(adapt_steps), float(adapt_low), float(adapt_high)
        self.adapt_lr = float(adapt_lr)
        self.passes, self.window, self.stride, self.exclusion_px = int(passes), int(window), int(stride), int(
            exclusion_px)

    uses_reference = False  # a frame alone is segmented without a plate; recordings go through segment_recording
    segments_recordings = True

    @torch.no_grad()
    def forward(self, image: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        """Masks (B, 1, H, W) of single frames (B, 3, H, W), no recording: ``frames``' masks, else the recording
        network's with an empty plate."""
        if self.frames is not None:
            return self.frames(image)
        b, _, h, w = image.shape
        return logits_to_mask(self.net(image, image.new_zeros(b, 4, h, w)))

    def _blend(self, logits: torch.Tensor, frame_prob: torch.Tensor | None) -> torch.Tensor:
        """The probability of arm (N, 1, H, W) from the recording network's logits and the single-frame one's."""
        prob = logits.softmax(dim=1)[:, 1:]
        return prob if frame_prob is None else (1 - self.frame_share) * prob + self.frame_share * frame_prob

    @torch.no_grad()
    def segment_recording(
        self, images: torch.Tensor, prior: torch.Tensor | None = None, rounds: list | None = None
    ) -> torch.Tensor:
        """Masks (N, 1, H, W) in {0, 1} of the frames ``images`` (N, 3, H, W) of one recording, in time order.

        Args:
            prior: (N, 1, H, W) in [0, 1], a prior silhouette per frame, or None.
            rounds: if given, every pass's masks are appended to it (the last is the result).
        """
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"a recording must be (N, 3, H, W), got {tuple(images.shape)}")
        if len(images) < 2:
            return self(images)  # one frame is no recording
        exclude = None
        frame_prob = None if self.frame_net is None else self.frame_net(images).softmax(dim=1)[:, 1:]
        first: tuple[torch.Tensor, torch.Tensor] | None = None  # the first pass's plates and probabilities
        for _ in range(self.passes):
            plate, support = background_plate(images, exclude, self.window, self.stride)
            plates = torch.cat([plate, support], dim=1)
            prob = self._blend(self.net(images, plates, prior), frame_prob)
            first = first or (plates, prob)
            masks = (prob > 0.5).to(images.dtype)
            if rounds is not None:
                rounds.append(masks)
            k = self.exclusion_px
            exclude = (F.max_pool2d(masks, 2 * k + 1, stride=1, padding=k) > 0.5) if k else masks > 0.5
        if self.adapt_steps:
            plates, prob = first
            label, known = confident_labels(prob, self.adapt_low, self.adapt_high, prior)
            tuned = adapt_to_recording(self.trained, images, plates, label, known, prior, self.adapt_steps,
                                       lr=self.adapt_lr)
            prob = self._blend(InferenceSegmenterNet(tuned, self.chunk)(images, plates, prior), frame_prob)
            masks = (prob > 0.5).to(images.dtype)
            if rounds is not None:
                rounds.append(masks)
        return masks


@torch.no_grad()
def plate_threshold(images: torch.Tensor, threshold: float = 0.12, window: int = 24, stride: int = 4) -> torch.Tensor:
    """The baseline without learning: arm where a frame differs from its recording's plain background plate by
    more than ``threshold`` (the largest channel difference, in [0, 1]); images (N, 3, H, W) of one recording in
    time order -> masks (N, 1, H, W) in {0, 1}. The arm's shadow and reflection fire, the arm where it stays
    (near the shoulder, in the plate) and a dark arm on dark clutter do not.

    Example:
        >>> frames = torch.ones(4, 3, 8, 8); frames[1, :, 2, 2] = 0.0
        >>> int(plate_threshold(frames, window=3)[1].sum())
        1
    """
    if len(images) < 2:
        return torch.zeros(len(images), 1, *images.shape[2:])
    plate, _ = background_plate(images, None, window, stride)
    return ((images - plate).abs().amax(dim=1, keepdim=True) > threshold).float()


def recording_segmenter(ckpt_path: str = "default", passes: int = RecordingSegmenter.default_passes,
                        window: int = 24, stride: int = 4, exclusion_px: int = 3,
                        frame_ckpt_path: str | None = "default", adapt_steps: int = 0, adapt_low: float = 0.1,
                        adapt_high: float = 0.9, adapt_lr: float = 3e-4,
                        frame_share: float = DEFAULT_FRAME_SHARE) -> RecordingSegmenter:
    """``segment=recording``: the recording-cue network of ``ckpt_path`` (``default``: the shipped one, trained
    by ``python train.py model=segmenter_recording``) as a :class:`RecordingSegmenter`; frames without a
    recording go to the single-frame segmenter of ``frame_ckpt_path`` (``default``: ``segment=learned``'s
    shipped one; None: the recording network with an empty plate), and with ``frame_share`` > 0 its
    probabilities blend into every pass of a recording."""
    path = DEFAULT_RECORDING_CHECKPOINT if str(ckpt_path) == "default" else ckpt_path
    frames = None if frame_ckpt_path is None else LearnedSegmenter(frame_ckpt_path, "segment.frame_ckpt_path")
    if frames is None and frame_share:
        raise ValueError(f"segment.frame_share={frame_share} blends in the single-frame segmenter: set "
                         f"segment.frame_share=0 with segment.frame_ckpt_path=null")
    return RecordingSegmenter(load_segmenter_net(path), passes, window, stride, exclusion_px, frames=frames,
                              adapt_steps=adapt_steps, adapt_low=adapt_low, adapt_high=adapt_high, adapt_lr=adapt_lr,
                              frame_net=None if frames is None else frames.net, frame_share=frame_share)


__all__ = ["DEFAULT_FRAME_SHARE", "DEFAULT_RECORDING_CHECKPOINT", "RecordingSegmenter", "plate_threshold",
           "recording_segmenter"]
