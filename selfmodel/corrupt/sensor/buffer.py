"""Camera effects on one (H, W, C) float32 buffer: the scene-frame loop's fast forms of the tensor functions.

:func:`selfmodel.corrupt.sensor.camera.apply_sensor` runs the whole camera on one frame as a numpy buffer (OpenCV
kernels, in-place updates). Two of its steps need more than one OpenCV call, and live here, each giving the
same bytes as its (B, C, H, W) tensor function in :mod:`selfmodel.corrupt.sensor.effects` (tested bit for bit):

- :func:`motion_blur_hwc`: :func:`~selfmodel.corrupt.sensor.effects.motion_blur` gathers along the flow for every pixel
  of the moving pixels' bounding box; here only the moving pixels themselves are sampled, all samples in one
  ``grid_sample`` call (the same sampler on the same coordinates, summed in the same order);
- :func:`vignetting_gain_hwc`: the vignetting field of :func:`~selfmodel.corrupt.sensor.effects.vignetting_field`
  spread over the channels (from squared radii cached per size), so one OpenCV multiply applies it (a numpy
  broadcast over a last axis of size 3 is several times slower).
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from selfmodel.corrupt.sensor.effects import _radius2


def motion_blur_hwc(image: np.ndarray, flow: np.ndarray, samples: int = 9) -> np.ndarray:
    """Average each moving pixel along its motion (centred on it): :func:`motion_blur` on one HWC frame.

    Args:
        image: (H, W, C) float32 (linear light; any range); it is updated in place and returned.
        flow: (H, W, 2) displacement (dx, dy) in pixels over the exposure; 0 where nothing moves (those pixels
            are not touched).
        samples: points averaged along the motion.

    Returns:
        ``image``, the moving pixels replaced by their average along the flow (bilinear samples, border
        clamped), bit for bit :func:`selfmodel.corrupt.sensor.effects.motion_blur` of the same frame.

    Example:
        >>> x = np.zeros((1, 9, 1), np.float32); x[0, 4] = 1.0
        >>> f = np.zeros((1, 9, 2), np.float32); f[..., 0] = 4.0
        >>> round(float(motion_blur_hwc(x, f, 5)[0, 4, 0]), 2)
        0.2
    """
    if image.ndim != 3 or image.dtype != np.float32:
        raise ValueError(f"expected an (H, W, C) float32 image, got {image.dtype} of shape {image.shape}")
    h, w = image.shape[:2]
    if flow.shape != (h, w, 2):
        raise ValueError(f"flow must have shape {(h, w, 2)}, got {flow.shape}")
    moving = (flow[..., 0] != 0) | (flow[..., 1] != 0)  # |flow| > 0 (a reduction over an axis of 2 is slow)
    if not moving.any():
        return image
    v, u = np.nonzero(moving)
    fl = torch.from_numpy(np.ascontiguousarray(flow[v, u], dtype=np.float32))  # (N, 2)
    xs = torch.from_numpy(u.astype(np.float32))
    ys = torch.from_numpy(v.astype(np.float32))
    # The coordinates motion_blur computes, per moving pixel, for every sample at once (the same float32
    # operations on the same operands: the same values).
    t = torch.linspace(-0.5, 0.5, samples)[:, None]
    gx = (xs + t * fl[:, 0] + 0.5) / w * 2 - 1
    gy = (ys + t * fl[:, 1] + 0.5) / h * 2 - 1
    src = torch.from_numpy(image).permute(2, 0, 1)[None]
    taps = F.grid_sample(src, torch.stack([gx, gy], dim=-1)[None], mode="bilinear", padding_mode="border",
                         align_corners=False)[0]  # (C, samples, N)
    acc = torch.zeros((image.shape[2], len(v)), dtype=torch.float32)
    for k in range(samples):  # summed in motion_blur's order: the same rounding
        acc += taps[:, k]
    image[v, u] = (acc / samples).T.numpy()
    return image


@functools.lru_cache(maxsize=8)
def _radius2_hwc(height: int, width: int, sensor: tuple[int, int] | None, channels: int) -> np.ndarray:
    r2 = _radius2(height, width, sensor).numpy()
    out = cv2.merge([r2] * channels)  # several times faster than np.repeat over a last axis
    out.flags.writeable = False
    return out


def vignetting_gain_hwc(
    height: int, width: int, strength: float, sensor: tuple[int, int] | None = None, channels: int = 3
) -> np.ndarray:
    """(H, W, channels) float32 gain of :func:`vignetting_field` (the same values), one per channel:
    ``1 - strength * r2`` in float32 from the cached squared radii, as the tensor function computes it.

    Example:
        >>> g = vignetting_gain_hwc(64, 64, 0.4)
        >>> g.shape, round(float(g[0, 0, 2]), 2), round(float(g[32, 32, 0]), 3)
        ((64, 64, 3), 0.61, 1.0)
    """
    if not 0.0 <= strength <= 1.0:
        raise ValueError(f"vignetting strength must be in [0, 1], got {strength}")
    sensor = None if sensor is None else (int(sensor[0]), int(sensor[1]))
    r2 = _radius2_hwc(int(height), int(width), sensor, int(channels))
    s = float(np.float32(strength))
    return cv2.subtract((1.0,) * 4, cv2.multiply(r2, (s,) * 4))


__all__ = ["motion_blur_hwc", "vignetting_gain_hwc"]
