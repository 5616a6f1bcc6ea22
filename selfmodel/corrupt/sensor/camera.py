"""The whole camera: one frame's parameters (:class:`SensorParams`), their documented ranges
(:class:`SensorRanges`), the seeded draw (:func:`sample_sensor`) and the pipeline (:func:`apply_sensor`).

Order (as in a camera): decode to linear light (x^2.2) → defocus → motion blur → exposure → white balance →
vignetting → Poisson–Gaussian noise → tone curve (x^(1/gamma)) → 8-bit → JPEG. Neutral parameters return the
frame unchanged, and :meth:`SensorRanges.off` switches every effect off.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
import torch

from selfmodel.base.checks import check_in_range, check_names, check_range_pair, dataclass_settings
from selfmodel.corrupt.sensor.buffer import motion_blur_hwc, vignetting_gain_hwc
from selfmodel.corrupt.sensor.effects import DISPLAY_GAMMA, disc_kernel

# uint8 display value -> linear light, exactly (the renderer's output is display-encoded with gamma 2.2)
_BLACK = np.float32(1e-30)
_DECODE_LUT = ((np.arange(256, dtype=np.float32) / np.float32(255.0)) ** np.float32(DISPLAY_GAMMA)).astype(np.float32)


def _per_channel(*values: float) -> tuple[float, float, float, float]:
    """An OpenCV scalar for a 3-channel float32 buffer: one value for every channel, or one per channel,
    each rounded to float32 first (what numpy's float32 arithmetic uses; a bare float would be applied to
    the first channel only)."""
    v = [float(np.float32(x)) for x in values]
    return (v[0],) * 4 if len(v) == 1 else (v[0], v[1], v[2], 0.0)


_ONES = _per_channel(1.0)


# Where the sensor settings sit in a training config (errors name SENSOR_KEY.<setting>).
SENSOR_KEY = "background.sensor"


# -- the whole camera ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SensorRanges:
    """Documented ranges of every effect (uniform draws; ``(x, x)`` fixes a value; ``enabled`` false: off).

    Neutral values: ev 0, gamma 2.2 (the renderer's own encoding), gains 1, vignetting 0, defocus 0,
    motion 0, noise 0, JPEG quality 0 (no compression).
    """

    exposure_ev: tuple[float, float] = (-1.0, 0.7)
    gamma: tuple[float, float] = (1.8, 2.6)
    white_balance: tuple[float, float] = (0.8, 1.25)  # red and blue gains (green 1)
    vignetting: tuple[float, float] = (0.0, 0.5)  # darkening of the sensor's corners
    defocus_px: tuple[float, float] = (0.0, 2.5)  # disc radius at the render's size
    motion: tuple[float, float] = (0.0, 0.15)  # share of the move to the previous pose during the exposure
    motion_prob: float = 0.5  # share of frames with motion blur
    shot_noise: tuple[float, float] = (0.0, 0.01)  # variance per unit intensity
    read_noise: tuple[float, float] = (0.0, 0.0005)  # variance
    jpeg_quality: tuple[int, int] = (40, 95)  # 0: no JPEG
    enabled: tuple[str, ...] = ("exposure", "gamma", "white_balance", "vignetting", "defocus", "motion", "noise",
                                "jpeg")

    EFFECTS = ("exposure", "gamma", "white_balance", "vignetting", "defocus", "motion", "noise", "jpeg")

    @classmethod
    def from_config(cls, values: dict | None, key: str = SENSOR_KEY) -> SensorRanges:
        """Build from a config mapping with every key optional; a bad key or value raises one ValueError
        naming ``key.<setting>`` (``key``: where the mapping sits in the user's config)."""
        out = cls(**dataclass_settings(cls, values, key, "a sensor setting"))
        enabled = check_names(f"{key}.enabled", out.enabled, cls.EFFECTS)
        checks = {"exposure_ev": (-8, 8), "gamma": (0.5, 4), "white_balance": (0.3, 3), "vignetting": (0, 1),
                  "defocus_px": (0, 30), "motion": (0, 1), "shot_noise": (0, 1), "read_noise": (0, 1),
                  "jpeg_quality": (0, 100)}
        for name, (lo, hi) in checks.items():
            check_range_pair(f"{key}.{name}", getattr(out, name), lo, hi)
        jq = out.jpeg_quality
        if 0 < jq[0] < 1:
            raise ValueError(f"{key}.jpeg_quality must be 0 (off) or in [1, 100]")
        check_in_range(f"{key}.motion_prob", out.motion_prob, 0.0, 1.0)
        return replace(out, enabled=enabled)

    @classmethod
    def off(cls) -> SensorRanges:
        return cls(enabled=())


@dataclass
class SensorParams:
    """One frame's camera: the neutral defaults change nothing."""

    exposure_ev: float = 0.0
    gamma: float = DISPLAY_GAMMA
    gains: tuple[float, float, float] = (1.0, 1.0, 1.0)
    vignetting: float = 0.0
    defocus_px: float = 0.0
    motion: float = 0.0
    shot_noise: float = 0.0
    read_noise: float = 0.0
    jpeg_quality: int = 0

    def is_neutral(self) -> bool:
        return self == SensorParams()


def sample_sensor(rng: np.random.Generator, ranges: SensorRanges) -> SensorParams:
    """Draw one frame's :class:`SensorParams` (disabled effects stay neutral)."""
    on = set(ranges.enabled)
    p = SensorParams()
    u = lambda pair: float(rng.uniform(*pair))  # noqa: E731
    if "exposure" in on:
        p.exposure_ev = u(ranges.exposure_ev)
    if "gamma" in on:
        p.gamma = u(ranges.gamma)
    if "white_balance" in on:
        p.gains = (u(ranges.white_balance), 1.0, u(ranges.white_balance))
    if "vignetting" in on:
        p.vignetting = u(ranges.vignetting)
    if "defocus" in on:
        p.defocus_px = u(ranges.defocus_px)
    if "motion" in on and rng.uniform() < ranges.motion_prob:
        p.motion = u(ranges.motion)
    if "noise" in on:
        p.shot_noise, p.read_noise = u(ranges.shot_noise), u(ranges.read_noise)
    if "jpeg" in on and ranges.jpeg_quality[1] > 0:
        p.jpeg_quality = int(rng.integers(max(1, ranges.jpeg_quality[0]), ranges.jpeg_quality[1] + 1))
    return p


def apply_sensor(
    rgb: np.ndarray,
    params: SensorParams,
    flow: np.ndarray | None = None,
    sensor: tuple[int, int] | None = None,
    generator: torch.Generator | None = None,
) -> np.ndarray:
    """One rendered frame through the camera of ``params`` (see the module docstring for the order).

    The same chain as composing :func:`defocus`, :func:`motion_blur`, :func:`exposure`, :func:`white_balance`,
    :func:`vignetting`, :func:`poisson_gaussian_noise`, :func:`tone_curve` and :func:`jpeg` (tested against
    that composition), run on one (H, W, 3) float32 buffer with OpenCV's vectorised kernels and in-place
    updates: the frame-rendering loop's hot path, several times faster than the tensor functions at 480 x 480.

    Args:
        rgb: (H, W, 3) uint8, the render (the centred crop of a ``sensor = (width, height)`` sensor).
        params: the frame's camera; neutral parameters return ``rgb`` unchanged.
        flow: (H, W, 2) pixel motion over the exposure (for motion blur), or None.
        generator: for the noise.

    Returns:
        (H, W, 3) uint8.

    Example:
        >>> rgb = np.full((8, 8, 3), 128, np.uint8)
        >>> int(apply_sensor(rgb, SensorParams(exposure_ev=1.0))[0, 0, 0])
        175
    """
    if params.is_neutral():
        return rgb
    x = cv2.LUT(np.ascontiguousarray(rgb, dtype=np.uint8), _DECODE_LUT)  # linear light, float32, >= 0
    if params.defocus_px > 0:
        x = cv2.filter2D(x, -1, disc_kernel(params.defocus_px).numpy(), borderType=cv2.BORDER_REFLECT_101)
    if params.motion > 0 and flow is not None:
        # A sample per pixel of the longest motion (9 to 64): long streaks stay smooth, not ghosted copies.
        samples = int(min(64, max(9, np.ceil(max(float(flow.max()), -float(flow.min()))))))
        x = motion_blur_hwc(x, flow, samples)
    # The pointwise steps below are OpenCV calls on the whole buffer (a numpy broadcast over the last axis
    # of size 3 is several times slower); each does the same float32 operation per value as the tensor
    # function it replaces, so the bytes are the same. Every value is >= 0 here (a decoded image, blurred by
    # non-negative kernels), so clipping to [0, 1] is taking the minimum with 1.
    if params.exposure_ev:
        cv2.multiply(x, _per_channel(2.0 ** params.exposure_ev), dst=x)
        cv2.min(x, _ONES, dst=x)
    if params.gains != (1.0, 1.0, 1.0):
        cv2.multiply(x, _per_channel(*params.gains), dst=x)
        cv2.min(x, _ONES, dst=x)
    if params.vignetting:
        h, w = x.shape[:2]
        cv2.multiply(x, vignetting_gain_hwc(h, w, params.vignetting, sensor), dst=x)
    if params.shot_noise > 0 or params.read_noise > 0:
        if params.shot_noise < 0 or params.read_noise < 0:
            raise ValueError(f"noise variances must be >= 0, got shot={params.shot_noise}, read={params.read_noise}")
        sigma = cv2.multiply(x, _per_channel(params.shot_noise))
        cv2.add(sigma, _per_channel(params.read_noise), dst=sigma)
        cv2.sqrt(sigma, sigma)
        cv2.multiply(sigma, torch.randn(x.shape, generator=generator).numpy(), dst=sigma)
        cv2.add(x, sigma, dst=x)
    if params.gamma <= 0:
        raise ValueError(f"gamma must be > 0, got {params.gamma}")
    # Black is lifted to 1e-30 first: OpenCV's pow takes a slow path for zeros (5x the time of the whole
    # image), and 1e-30 ** (1 / gamma) still rounds to 0 for every gamma >= 0.5.
    np.clip(x, _BLACK, 1.0, out=x)
    x = cv2.pow(x, 1.0 / params.gamma)
    out = cv2.convertScaleAbs(x, alpha=255.0)  # round half to even and saturate, as to_uint8
    if params.jpeg_quality:
        if not 1 <= int(params.jpeg_quality) <= 100:
            raise ValueError(f"JPEG quality must be in [1, 100], got {params.jpeg_quality}")
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(out, cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_JPEG_QUALITY, int(params.jpeg_quality)])
        if not ok:
            raise RuntimeError("OpenCV could not JPEG-encode the image")
        out = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    return out
