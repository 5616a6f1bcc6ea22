"""The background plate of a recording: what each pixel shows when the arm is not there.

A recording is many frames of one room from one camera while the arm moves. For frame ``i`` the plate is, per
pixel, the median over the ``window`` frames of the recording nearest to it in time, taken only over the
frames where the pixel is not known to be arm (``exclude``: e.g. the masks of a first segmentation pass,
dilated). The median ignores what passes through a pixel in a minority of the frames (the arm, a moving
object, its shadow) and follows slow changes (exposure drift, a light switched) when the window is short.

``support`` says how much of the window a pixel's median used (1: every frame, 0: none). Where no frame of
the window is free, the plate falls back to the median over the whole window (arm included) with support 0:
pixels the arm covers in every frame (the shoulder, near the base) cannot be seen behind it, and a segmenter
that reads the plate must fall back on the frame itself there.

Example:
    >>> frames = torch.zeros(5, 3, 4, 4)
    >>> frames[2, :, 1, 1] = 1.0  # something passes through one pixel in one frame
    >>> plate, support = background_plate(frames, window=4)
    >>> float(plate[2, 0, 1, 1]), float(support.min())
    (0.0, 1.0)
"""

from __future__ import annotations

import torch

_EMPTY = 1000  # sorts after every 8-bit value: an excluded sample


def _window(centre: float, n: int, window: int) -> list[int]:
    """The ``window`` frames of ``range(n)`` nearest to ``centre`` (earlier first on ties), in order."""
    return sorted(sorted(range(n), key=lambda j: (abs(j - centre), j))[:window])


def _masked_median(stack: torch.Tensor, free: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-pixel lower median of ``stack`` (K, C, H, W) int16 over the samples where ``free`` (K, 1, H, W) bool,
    and how many samples that was (1, H, W); where none is free, the median of every sample."""
    if free is None:
        return stack.median(0).values, torch.full(stack.shape[2:], stack.shape[0])[None]
    kept = free.sum(0)  # (1, H, W)
    ranked = torch.where(free, stack, torch.full_like(stack, _EMPTY)).sort(0).values
    at = ((kept - 1) // 2).clamp(min=0).long().expand(1, *stack.shape[1:])
    median = ranked.gather(0, at)[0]
    if bool((kept == 0).any()):
        median = torch.where(kept > 0, median, stack.median(0).values)
    return median, kept


def background_plate(
    frames: torch.Tensor, exclude: torch.Tensor | None = None, window: int = 24, stride: int = 4
) -> tuple[torch.Tensor, torch.Tensor]:
    """The plate and its support for every frame of one recording.

    Args:
        frames: (N, C, H, W) frames of one recording in time order, values in [0, 1], N >= 2 (taken at 8 bits).
        exclude: (N, 1, H, W) bool, pixels not to use (the arm, as far as known); None: every pixel.
        window: how many frames each plate is taken from (>= 1; at most N).
        stride: frames in a row that share one plate (the one of the ``window`` frames nearest to their middle):
            a plate changes slowly, and a shared one costs ``stride`` times less.

    Returns:
        plate (N, C, H, W) in [0, 1], support (N, 1, H, W) in [0, 1].
    """
    if frames.ndim != 4:
        raise ValueError(f"frames must be (N, C, H, W), got {tuple(frames.shape)}")
    n = frames.shape[0]
    if n < 2:
        raise ValueError(f"a background plate needs a recording of at least 2 frames, got {n}")
    for name, value in (("window", window), ("stride", stride)):
        if isinstance(value, bool) or int(value) != value or value < 1:
            raise ValueError(f"the plate {name} must be an integer >= 1, got {value!r}")
    if exclude is not None and tuple(exclude.shape) != (n, 1, *frames.shape[2:]):
        raise ValueError(f"exclude must be (N, 1, H, W) = ({n}, 1, {frames.shape[2]}, {frames.shape[3]}), "
                         f"got {tuple(exclude.shape)}")
    levels = (frames.float().clamp(0, 1) * 255).round().to(torch.int16)
    plates = torch.empty(frames.shape, dtype=torch.float32)
    support = torch.empty(n, 1, *frames.shape[2:], dtype=torch.float32)
    k = min(int(window), n)
    for start in range(0, n, int(stride)):
        block = slice(start, min(start + int(stride), n))
        idx = _window((block.start + block.stop - 1) / 2, n, k)
        median, kept = _masked_median(levels[idx], None if exclude is None else ~exclude[idx].bool())
        plates[block] = median.float() / 255.0
        support[block] = kept.float() / len(idx)
    return plates, support


def recording_plates(
    frames: torch.Tensor, recording: torch.Tensor, exclude: torch.Tensor | None = None, window: int = 24,
    stride: int = 4,
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`background_plate` of every recording of a set of frames.

    Args:
        frames: (N, C, H, W); recording: (N,) integer ids (frames of one recording in time order, consecutive
            or not); exclude, window, stride: as :func:`background_plate`.

    Returns:
        plate (N, C, H, W) and support (N, 1, H, W); a recording of one frame gets a zero plate with support 0.
    """
    if recording.shape != (frames.shape[0],):
        raise ValueError(f"recording ids must be ({frames.shape[0]},), got {tuple(recording.shape)}")
    plates = torch.zeros_like(frames, dtype=torch.float32)
    support = torch.zeros(frames.shape[0], 1, *frames.shape[2:])
    for r in torch.unique(recording).tolist():
        idx = torch.nonzero(recording == r).flatten()
        if len(idx) < 2:
            continue
        p, s = background_plate(frames[idx], None if exclude is None else exclude[idx], window, stride)
        plates[idx], support[idx] = p, s
    return plates, support


__all__ = ["background_plate", "recording_plates"]
