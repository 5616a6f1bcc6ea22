"""A camera's optics and sensor applied to a rendered image: what a real webcam adds that a renderer does not.

The renderer gives clean display-referred colours. A real camera blurs (defocus, the robot's motion during
the exposure), darkens the corners (vignetting), exposes too much or too little, gets the white balance
wrong, adds shot and read noise, applies a tone curve and compresses to JPEG. Each effect is a pure function
on (B, C, H, W) float images in [0, 1] plus a thin ``nn.Module``; :mod:`selfmodel.corrupt.sensor.camera` runs them
in a camera's order. Every effect has a neutral value that leaves the image unchanged.

Downsampling to the data's resolution (:func:`area_downsample`) comes last, as the paper's camera resizes
its 640 × 480 frames.
"""

from __future__ import annotations

import functools
import math

import cv2
import kornia
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

DISPLAY_GAMMA = 2.2


def _check(image: torch.Tensor) -> None:
    if image.ndim != 4:
        raise ValueError(f"expected a (B, C, H, W) image, got shape {tuple(image.shape)}")


def exposure(image: torch.Tensor, ev: float | torch.Tensor) -> torch.Tensor:
    """Scale linear light by 2^ev and clip to [0, 1] (ev > 0 overexposes, < 0 underexposes).

    Args:
        image: (B, C, H, W) linear intensities in [0, 1].
        ev: exposure change in stops, a float or (B,) tensor.

    Example:
        >>> exposure(torch.full((1, 3, 2, 2), 0.25), 1.0)[0, 0, 0, 0].item()
        0.5
    """
    _check(image)
    gain = torch.as_tensor(2.0 ** torch.as_tensor(ev, dtype=image.dtype)).reshape(-1, 1, 1, 1)
    return (image * gain).clamp(0.0, 1.0)


def white_balance(image: torch.Tensor, gains: torch.Tensor) -> torch.Tensor:
    """Multiply each colour channel by its gain, clip to [0, 1].

    Args:
        image: (B, 3, H, W) in [0, 1].
        gains: (3,) or (B, 3) per-channel gains (1 = neutral).

    Example:
        >>> white_balance(torch.full((1, 3, 1, 1), 0.5), torch.tensor([1.2, 1.0, 0.8])).flatten().tolist()
        [0.6000000238418579, 0.5, 0.4000000238418579]
    """
    _check(image)
    g = torch.as_tensor(gains, dtype=image.dtype).reshape(-1, image.shape[1], 1, 1)
    return (image * g).clamp(0.0, 1.0)


@functools.lru_cache(maxsize=8)
def _radius2(height: int, width: int, sensor: tuple[int, int] | None) -> torch.Tensor:
    sw, sh = sensor if sensor is not None else (width, height)
    ys = torch.arange(height, dtype=torch.float32) + 0.5 - height / 2
    xs = torch.arange(width, dtype=torch.float32) + 0.5 - width / 2
    return (ys[:, None] ** 2 + xs[None, :] ** 2) / ((sw / 2) ** 2 + (sh / 2) ** 2)


def vignetting_field(
    height: int, width: int, strength: float, sensor: tuple[int, int] | None = None
) -> torch.Tensor:
    """(1, 1, H, W) gain 1 - strength * (r / r_corner)^2, r from the sensor's centre.

    ``sensor = (sensor_width, sensor_height)``: the image is the centred crop of a larger sensor whose corner
    gets exactly ``1 - strength`` (default: the image is the whole sensor).
    """
    if not 0.0 <= strength <= 1.0:
        raise ValueError(f"vignetting strength must be in [0, 1], got {strength}")
    sensor = None if sensor is None else (int(sensor[0]), int(sensor[1]))
    return (1.0 - strength * _radius2(int(height), int(width), sensor))[None, None]


def vignetting(image: torch.Tensor, strength: float, sensor: tuple[int, int] | None = None) -> torch.Tensor:
    """Darken towards the corners: the sensor's corner by the factor ``1 - strength`` (see
    :func:`vignetting_field`).

    Example:
        >>> out = vignetting(torch.ones(1, 3, 64, 64), 0.4)
        >>> round(out[0, 0, 0, 0].item(), 2), round(out[0, 0, 32, 32].item(), 3)
        (0.61, 1.0)
    """
    _check(image)
    if strength == 0.0:
        return image
    return image * vignetting_field(image.shape[-2], image.shape[-1], strength, sensor).to(image)


def disc_kernel(radius: float) -> torch.Tensor:
    """(k, k) normalised anti-aliased disc of ``radius`` pixels (a defocused lens's point spread)."""
    half = max(1, int(math.ceil(radius)))
    ax = torch.arange(-half, half + 1, dtype=torch.float32)
    r = torch.sqrt(ax[:, None] ** 2 + ax[None, :] ** 2)
    k = (radius + 0.5 - r).clamp(0.0, 1.0)
    return k / k.sum()


def defocus(image: torch.Tensor, radius: float) -> torch.Tensor:
    """Out-of-focus blur: convolution with a disc of ``radius`` pixels (0: unchanged), reflected borders.

    Example:
        >>> x = torch.zeros(1, 1, 9, 9); x[0, 0, 4, 4] = 1.0
        >>> round(defocus(x, 2.0).sum().item(), 4)
        1.0
    """
    _check(image)
    if radius <= 0.0:
        return image
    kernel = disc_kernel(radius)
    if image.device.type == "cpu" and image.dtype == torch.float32 and not image.requires_grad:
        # OpenCV's filter is several times faster than a dense conv on CPU; same kernel, same reflected border.
        k = kernel.numpy()
        out = [cv2.filter2D(np.ascontiguousarray(img.permute(1, 2, 0).numpy()), -1, k,
                            borderType=cv2.BORDER_REFLECT_101) for img in image]
        out = [o[..., None] if o.ndim == 2 else o for o in out]
        return torch.from_numpy(np.stack(out)).permute(0, 3, 1, 2).contiguous()
    return kornia.filters.filter2d(image, kernel[None].to(image), border_type="reflect")


def motion_blur(image: torch.Tensor, flow: torch.Tensor, samples: int = 9) -> torch.Tensor:
    """Average the image along each pixel's motion during the exposure (centred on the pixel).

    Args:
        image: (B, C, H, W).
        flow: (B, 2, H, W) displacement (dx, dy) in pixels over the whole exposure; 0 where nothing moves
            (those pixels stay bit-exact).
        samples: points averaged along the motion.

    Example:
        >>> x = torch.zeros(1, 1, 1, 9); x[..., 4] = 1.0
        >>> f = torch.zeros(1, 2, 1, 9); f[:, 0] = 4.0
        >>> round(motion_blur(x, f, 5)[0, 0, 0, 4].item(), 2)
        0.2
    """
    _check(image)
    b, _, h, w = image.shape
    if flow.shape != (b, 2, h, w):
        raise ValueError(f"flow must have shape {(b, 2, h, w)}, got {tuple(flow.shape)}")
    moving = flow.abs().amax(dim=1, keepdim=True) > 0
    if not bool(moving.any()):
        return image
    # Only the rows and columns where something moves are gathered (the robot is a small part of a frame).
    rows = torch.nonzero(moving.any(dim=(0, 1, 3)))[:, 0]
    cols = torch.nonzero(moving.any(dim=(0, 1, 2)))[:, 0]
    r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    fl = flow[:, :, r0:r1, c0:c1]
    ys, xs = torch.meshgrid(torch.arange(r0, r1, dtype=image.dtype), torch.arange(c0, c1, dtype=image.dtype),
                            indexing="ij")
    acc = torch.zeros((b, image.shape[1], r1 - r0, c1 - c0), dtype=image.dtype)
    for t in torch.linspace(-0.5, 0.5, samples):
        gx = (xs + t * fl[:, 0] + 0.5) / w * 2 - 1
        gy = (ys + t * fl[:, 1] + 0.5) / h * 2 - 1
        acc += F.grid_sample(image, torch.stack([gx, gy], dim=-1), mode="bilinear", padding_mode="border",
                             align_corners=False)
    out = image.clone()
    out[:, :, r0:r1, c0:c1] = torch.where(moving[:, :, r0:r1, c0:c1], acc / samples, image[:, :, r0:r1, c0:c1])
    return out


def poisson_gaussian_noise(
    image: torch.Tensor, shot: float, read: float, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Sensor noise with variance ``shot * x + read`` at intensity x (Gaussian approximation of
    Poisson shot noise plus Gaussian read noise), clipped to [0, 1].

    Args:
        image: (B, C, H, W) linear intensities in [0, 1].
        shot: variance per unit intensity (1 / full-well electrons); read: read-noise variance.
        generator: torch Generator for the noise.

    Example:
        >>> g = torch.Generator().manual_seed(0)
        >>> y = poisson_gaussian_noise(torch.full((1, 1, 200, 200), 0.5), 0.01, 0.0001, g)
        >>> round(y.var().item(), 4)  # 0.01 * 0.5 + 0.0001
        0.0051
    """
    _check(image)
    if shot <= 0.0 and read <= 0.0:
        return image
    if shot < 0 or read < 0:
        raise ValueError(f"noise variances must be >= 0, got shot={shot}, read={read}")
    sigma = torch.sqrt(shot * image.clamp(min=0.0) + read)
    z = torch.randn(image.shape, generator=generator, dtype=image.dtype)
    return (image + sigma * z).clamp(0.0, 1.0)


def tone_curve(image: torch.Tensor, gamma: float) -> torch.Tensor:
    """Encode linear light for display: x^(1/gamma) (gamma 1: linear).

    Example:
        >>> round(tone_curve(torch.full((1, 1, 1, 1), 0.25), 2.0).item(), 3)
        0.5
    """
    _check(image)
    if gamma <= 0:
        raise ValueError(f"gamma must be > 0, got {gamma}")
    return image.clamp(0.0, 1.0) ** (1.0 / gamma)


def jpeg(image: torch.Tensor, quality: int) -> torch.Tensor:
    """JPEG-compress and decode each image at ``quality`` (1-100, OpenCV's encoder); 8-bit quantised.

    Example:
        >>> x = torch.rand(1, 3, 16, 16, generator=torch.Generator().manual_seed(0))
        >>> (jpeg(x, 100) - x).abs().mean().item() < 0.02
        True
    """
    _check(image)
    if not 1 <= int(quality) <= 100:
        raise ValueError(f"JPEG quality must be in [1, 100], got {quality}")
    out = []
    for img in to_uint8(image):
        ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(img[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
        if not ok:
            raise RuntimeError("OpenCV could not JPEG-encode the image")
        out.append(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1])
    return from_uint8(np.stack(out)).to(image.dtype)


def to_uint8(image: torch.Tensor) -> np.ndarray:
    """(B, C, H, W) float in [0, 1] -> (B, H, W, C) uint8 (rounded)."""
    return (image.clamp(0, 1) * 255.0).round().to(torch.uint8).permute(0, 2, 3, 1).contiguous().numpy()


def from_uint8(array: np.ndarray) -> torch.Tensor:
    """(B, H, W, C) uint8 -> (B, C, H, W) float32 in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(array)).permute(0, 3, 1, 2).float() / 255.0


def area_downsample(frames: np.ndarray, size: int) -> np.ndarray:
    """(B, H, W, C) or (B, H, W) uint8 square frames -> side ``size`` by pixel-area averaging (OpenCV's
    INTER_AREA, exact for fractional factors such as 480 -> 100)."""
    if frames.shape[1] == size and frames.shape[2] == size:
        return frames
    return np.stack([cv2.resize(f, (size, size), interpolation=cv2.INTER_AREA) for f in frames])


def center_crop_square(image: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) -> (B, C, S, S), S = min(H, W), the centred square (the square camera)."""
    _check(image)
    h, w = image.shape[-2:]
    s = min(h, w)
    top, left = (h - s) // 2, (w - s) // 2
    return image[..., top : top + s, left : left + s]


class Exposure(nn.Module):
    """Module form of :func:`exposure`."""

    def __init__(self, ev: float) -> None:
        super().__init__()
        self.ev = ev

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return exposure(image, self.ev)


class WhiteBalance(nn.Module):
    """Module form of :func:`white_balance`."""

    def __init__(self, gains: tuple[float, float, float]) -> None:
        super().__init__()
        self.register_buffer("gains", torch.tensor(gains, dtype=torch.float32))

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return white_balance(image, self.gains)


class Vignetting(nn.Module):
    """Module form of :func:`vignetting`."""

    def __init__(self, strength: float, sensor: tuple[int, int] | None = None) -> None:
        super().__init__()
        self.strength, self.sensor = strength, sensor

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return vignetting(image, self.strength, self.sensor)


class Defocus(nn.Module):
    """Module form of :func:`defocus`."""

    def __init__(self, radius: float) -> None:
        super().__init__()
        self.radius = radius

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return defocus(image, self.radius)


class MotionBlur(nn.Module):
    """Module form of :func:`motion_blur`."""

    def __init__(self, samples: int = 9) -> None:
        super().__init__()
        self.samples = samples

    def forward(self, image: torch.Tensor, flow: torch.Tensor) -> torch.Tensor:
        return motion_blur(image, flow, self.samples)


class PoissonGaussianNoise(nn.Module):
    """Module form of :func:`poisson_gaussian_noise`."""

    def __init__(self, shot: float, read: float) -> None:
        super().__init__()
        self.shot, self.read = shot, read

    def forward(self, image: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return poisson_gaussian_noise(image, self.shot, self.read, generator)


class ToneCurve(nn.Module):
    """Module form of :func:`tone_curve`."""

    def __init__(self, gamma: float) -> None:
        super().__init__()
        self.gamma = gamma

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return tone_curve(image, self.gamma)


class Jpeg(nn.Module):
    """Module form of :func:`jpeg`."""

    def __init__(self, quality: int) -> None:
        super().__init__()
        self.quality = quality

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return jpeg(image, self.quality)
