"""The learned segmenter's network: a compact U-Net on RGB (+ positional encoding) (+ motion cue).

Input channels, concatenated in this order:
- the RGB image, (B, 3, H, W) in [0, 1];
- gamma(x, y) of normalised pixel coordinates (``pe_bands`` = L >= 1: 2 (1 + 2L) channels; L = 0: off);
- optionally a motion cue from a reference frame of the same static scene with the arm elsewhere:
  ``motion="diff"`` adds |image - reference| (3 channels), ``motion="both"`` adds the reference itself;
- or the recording cue (``motion="plate"``): the frame's background plate from the other frames of its
  recording (:mod:`selfmodel.background.plate`), |image - plate| and the plate's support (7 channels), and a
  prior silhouette of the arm with a flag saying whether there is one (2 channels: the self-model's prediction
  for the frame's joint angles, or zeros).

The robot's links are ~3 px wide, so the first level stays at full resolution and the deepest level is
1/8 of it (a ~100 px receptive field at 100x100 that sees the white base and the whole arm).

Weights and activations are kept channels-last (NHWC): oneDNN's convolutions are ~1.4x faster that way on a
CPU at these widths (forward + backward, one thread), with the same numbers up to float rounding.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from selfmodel.encoding import pixel_coordinate_encoding

MOTION_MODES = ("none", "diff", "both", "plate")
PLATE_CHANNELS = 7  # plate, |image - plate|, support
PRIOR_CHANNELS = 2  # prior silhouette, prior present
NORM_MODES = ("none", "image", "channel")
# the settings of ``model.module`` (and a checkpoint's hyper-parameters) that define the network
NET_KEYS = ("pe_bands", "motion_cue", "motion_input", "width", "depth")
# keys a checkpoint may lack (its network then has the default: no input normalisation, no recording cue)
OPTIONAL_NET_KEYS = {"input_norm": "none", "recording_cue": False}


def net_kwargs(hparams) -> dict:
    """SegmenterNet keyword arguments from a segmenter's settings (``model.module``, a checkpoint's
    ``hyper_parameters``)."""
    motion = hparams["motion_input"] if hparams["motion_cue"] else "none"
    if hparams.get("recording_cue", False):
        motion = "plate"
    return {
        "pe_bands": hparams["pe_bands"],
        "motion": motion,
        "width": hparams["width"],
        "depth": hparams["depth"],
        "input_norm": hparams.get("input_norm", OPTIONAL_NET_KEYS["input_norm"]),
    }


def normalise_input(image: torch.Tensor, mode: str = "none", eps: float = 0.02) -> torch.Tensor:
    """Per-image input normalisation, the same at training and at test (``SegmenterNet.input_norm``).

    ``image``: ``(B, C, H, W)`` in [0, 1]. ``mode``:

    - ``"none"``: the image as it is;
    - ``"image"``: every image minus its mean over all channels and pixels, divided by its standard deviation
      (+ ``eps``): invariant to exposure and contrast (gain and offset), keeps the colour ratios;
    - ``"channel"``: the same per channel of every image: also invariant to white balance (a gain per channel).

    ``eps`` keeps a flat (nearly constant) frame from being amplified into its noise. Returns ``(B, C, H, W)``,
    zero mean and about unit variance per image (or channel) for ``"image"`` / ``"channel"``.

    Example:
        >>> x = torch.rand(2, 3, 8, 8)
        >>> y = normalise_input(0.5 * x + 0.1, "image")
        >>> torch.allclose(y, normalise_input(x, "image", eps=0.04), atol=1e-5)
        True
    """
    if mode not in NORM_MODES:
        raise ValueError(f"input_norm must be one of {NORM_MODES}, got {mode!r}")
    if image.ndim != 4:
        raise ValueError(f"expected an image of shape (B, C, H, W), got {tuple(image.shape)}")
    if mode == "none":
        return image
    dims = (1, 2, 3) if mode == "image" else (2, 3)
    std, mean = torch.std_mean(image, dim=dims, keepdim=True, correction=0)
    return (image - mean) / (std + eps)


class InputNorm(nn.Module):
    """:func:`normalise_input` as a module (no parameters)."""

    def __init__(self, mode: str = "none", eps: float = 0.02) -> None:
        super().__init__()
        if mode not in NORM_MODES:
            raise ValueError(f"input_norm must be one of {NORM_MODES}, got {mode!r}")
        self.mode, self.eps = mode, eps

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return normalise_input(image, self.mode, self.eps)


def motion_features(image: torch.Tensor, reference: torch.Tensor, mode: str) -> torch.Tensor:
    """Motion-cue channels for ``mode`` in {"diff", "both"}: (B, 3, H, W)."""
    if reference.shape != image.shape:
        raise ValueError(f"reference {tuple(reference.shape)} must match image {tuple(image.shape)}")
    if mode == "diff":
        return (image - reference).abs()
    if mode == "both":
        return reference
    raise ValueError(f"motion mode must be 'diff' or 'both' here, got {mode!r}")


def plate_features(image: torch.Tensor, plate: torch.Tensor, prior: torch.Tensor | None) -> torch.Tensor:
    """The recording cue's channels (B, 9, H, W): plate, |image - plate|, support, prior, prior present.

    Args:
        image: (B, 3, H, W) in [0, 1].
        plate: (B, 4, H, W): the background plate (3 channels) and its support (1), in [0, 1]; an all-zero
            plate with support 0 says "no recording".
        prior: None (no prior), (B, 1, H, W) in [0, 1] (a prior silhouette of the arm for every frame) or
            (B, 2, H, W) (the silhouette and, per pixel, 1 where the frame has one, 0 where not).
    """
    b, _, h, w = image.shape
    if plate.shape != (b, 4, h, w):
        raise ValueError(f"the plate must be (B, 4, H, W) = ({b}, 4, {h}, {w}), got {tuple(plate.shape)}")
    if prior is None:
        prior = image.new_zeros(b, 2, h, w)
    elif prior.shape == (b, 1, h, w):
        prior = torch.cat([prior, torch.ones_like(prior)], dim=1)
    elif prior.shape != (b, 2, h, w):
        raise ValueError(f"the prior must be (B, 1, H, W) or (B, 2, H, W) with B, H, W = {b}, {h}, {w}, "
                         f"got {tuple(prior.shape)}")
    rgb = plate[:, :3]
    return torch.cat([rgb, (image - rgb).abs(), plate[:, 3:], prior.to(image.dtype)], dim=1)


def cue_channels(
    image: torch.Tensor, reference: torch.Tensor | None, prior: torch.Tensor | None, motion: str, input_norm: str
) -> torch.Tensor | None:
    """The channels a cue adds after the image and its encoding (None for ``motion="none"``): the motion cue's
    (:func:`motion_features` of the normalised reference) or the recording cue's (:func:`plate_features`).
    ``image`` is the network's input as normalised (:func:`normalise_input`)."""
    if motion == "none":
        return None
    if reference is None:
        what = "its recording's plate" if motion == "plate" else "a reference frame"
        raise ValueError(f"this segmenter uses the {'recording' if motion == 'plate' else 'motion'} cue "
                         f"({motion!r}): pass {what}")
    if motion == "plate":
        return plate_features(image, reference, prior)
    return motion_features(image, normalise_input(reference, input_norm), motion)


def _conv(cin: int, cout: int, dilation: int = 1) -> list[nn.Module]:
    return [
        nn.Conv2d(cin, cout, 3, padding=dilation, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    ]


def _block(cin: int, cout: int, dilation: int = 1, convs: int = 2) -> nn.Sequential:
    layers = _conv(cin, cout)
    for _ in range(convs - 1):
        layers += _conv(cout, cout, dilation)
    return nn.Sequential(*layers)


class SegmenterNet(nn.Module):
    """Compact U-Net producing 2-class logits (background, robot) per pixel.

    Args:
        pe_bands: L frequency bands of the coordinate encoding; 0 turns the encoding off.
        motion: "none" | "diff" | "both" (see the module docstring).
        width: channels at full resolution; level k has width * 2^k.
        depth: number of 2x downsamplings (1..4).
        input_norm: per-image normalisation of the image (and reference) before the network: "none",
            "image" or "channel" (:func:`normalise_input`); the positional encoding is not normalised.
    """

    def __init__(
        self, pe_bands: int = 4, motion: str = "none", width: int = 12, depth: int = 3, input_norm: str = "none"
    ) -> None:
        super().__init__()
        if input_norm not in NORM_MODES:
            raise ValueError(f"input_norm must be one of {NORM_MODES}, got {input_norm!r}")
        if pe_bands < 0:
            raise ValueError(f"pe_bands must be >= 0 (0 = no positional encoding), got {pe_bands}")
        if motion not in MOTION_MODES:
            raise ValueError(f"motion must be one of {MOTION_MODES}, got {motion!r}")
        if width < 1:
            raise ValueError(f"width must be >= 1, got {width}")
        if not 1 <= depth <= 4:
            raise ValueError(f"depth must be in 1..4, got {depth}")
        self.pe_bands = pe_bands
        self.motion = motion
        self.input_norm = input_norm
        self.pe_channels = 0 if pe_bands == 0 else 2 * (1 + 2 * pe_bands)
        extra = {"none": 0, "diff": 3, "both": 3, "plate": PLATE_CHANNELS + PRIOR_CHANNELS}[motion]
        self.in_channels = 3 + self.pe_channels + extra
        widths = [width * 2**k for k in range(depth + 1)]
        self.down = nn.ModuleList([_block(self.in_channels, widths[0])])
        for k in range(1, depth + 1):
            self.down.append(_block(widths[k - 1], widths[k], dilation=2 if k == depth else 1))
        # decoder: one conv per level keeps the cost of the full-resolution level low
        self.up = nn.ModuleList(
            [_block(widths[k + 1] + widths[k], widths[k], convs=1) for k in reversed(range(depth))]
        )
        self.head = nn.Conv2d(widths[0], 2, 1)
        self._pe_cache: dict[tuple[int, int], torch.Tensor] = {}
        self.to(memory_format=torch.channels_last)

    def encoding(self, height: int, width: int, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
        """(pe_channels, H, W) coordinate encoding, cached per size."""
        key = (height, width)
        if key not in self._pe_cache:
            self._pe_cache[key] = pixel_coordinate_encoding(height, width, self.pe_bands)
        return self._pe_cache[key].to(device=device, dtype=dtype)

    def inputs(
        self, image: torch.Tensor, reference: torch.Tensor | None = None, prior: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The concatenated input tensor (B, in_channels, H, W); ``reference``: the motion cue's frame, or the
        recording cue's plate and support (B, 4, H, W); ``prior``: the recording cue's prior silhouette."""
        if image.ndim != 4 or image.shape[1] != 3:
            raise ValueError(f"expected an image of shape (B, 3, H, W), got {tuple(image.shape)}")
        b, _, h, w = image.shape
        image = normalise_input(image, self.input_norm)
        parts = [image]
        if self.pe_channels:
            parts.append(self.encoding(h, w, image.device, image.dtype).expand(b, -1, -1, -1))
        cue = cue_channels(image, reference, prior, self.motion, self.input_norm)
        if cue is not None:
            parts.append(cue)
        return torch.cat(parts, dim=1)

    def forward(
        self, image: torch.Tensor, reference: torch.Tensor | None = None, prior: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Logits (B, 2, H, W) for image (B, 3, H, W) in [0, 1] and, with a motion cue, its reference (with the
        recording cue: its plate and support, and optionally a prior silhouette)."""
        x = self.inputs(image, reference, prior).contiguous(memory_format=torch.channels_last)
        skips = []
        for k, block in enumerate(self.down):
            if k > 0:
                x = F.max_pool2d(x, 2, ceil_mode=True)
            x = block(x)
            skips.append(x)
        for block, skip in zip(self.up, reversed(skips[:-1]), strict=True):
            x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            x = block(torch.cat([x, skip], dim=1))
        return self.head(x)


def logits_to_mask(logits: torch.Tensor) -> torch.Tensor:
    """Argmax over the 2 classes: (B, 2, H, W) logits -> (B, 1, H, W) float mask in {0, 1}."""
    if logits.ndim != 4 or logits.shape[1] != 2:
        raise ValueError(f"expected logits of shape (B, 2, H, W), got {tuple(logits.shape)}")
    return logits.argmax(dim=1, keepdim=True).to(logits.dtype)
