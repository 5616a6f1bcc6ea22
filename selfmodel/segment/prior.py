"""Prior silhouettes for the recording cue's training: the true silhouette, degraded the way a self-model's
prediction is wrong.

A self-model fitted to a recording predicts the arm's silhouette for each frame's joint angles; early in its
training, or on masks of a cluttered room, that prediction is blurred at the distal links, a few pixels off,
too thin or too fat, and hazy where the room fooled the first masks. The segmenter learns to use such a prior
(and to ignore its errors) from :func:`perturbed_prior`: the arm's whole silhouette (occluders ignored, as the
self-model predicts it) with, per frame, a random shift, blur, erosion or dilation, haze and false blobs.

Example:
    >>> body = torch.zeros(2, 1, 32, 32); body[:, :, 8:24, 14:18] = 1.0
    >>> prior = perturbed_prior(body, torch.Generator().manual_seed(0))
    >>> prior.shape, bool(((prior >= 0) & (prior <= 1)).all())
    (torch.Size([2, 1, 32, 32]), True)
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from kornia.filters import gaussian_blur2d

MAX_SHIFT_PX = 3
MAX_BLUR_SIGMA = 2.0
MAX_MORPH_PX = 2


def _u(g: torch.Generator, n: int, lo: float, hi: float) -> torch.Tensor:
    return lo + (hi - lo) * torch.rand(n, generator=g)


def perturbed_prior(body: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """A degraded copy of ``body`` (B, 1, H, W) in {0, 1} (see the module docstring); (B, 1, H, W) in [0, 1].

    Per frame: an integer shift of up to :data:`MAX_SHIFT_PX` px, erosion or dilation by up to
    :data:`MAX_MORPH_PX` px, a Gaussian blur of sigma up to :data:`MAX_BLUR_SIGMA`, a contrast of 0.5-1 with a
    haze of 0-0.15 and, in half the frames, a false blob.
    """
    if body.ndim != 4 or body.shape[1] != 1:
        raise ValueError(f"body must be (B, 1, H, W), got {tuple(body.shape)}")
    b, _, h, w = body.shape
    g = generator
    out = body.float().clone()
    shifts = torch.randint(-MAX_SHIFT_PX, MAX_SHIFT_PX + 1, (b, 2), generator=g)
    morph = torch.randint(-MAX_MORPH_PX, MAX_MORPH_PX + 1, (b,), generator=g)
    sigma = _u(g, b, 0.0, MAX_BLUR_SIGMA)
    contrast, haze = _u(g, b, 0.5, 1.0), _u(g, b, 0.0, 0.15)
    blob = torch.rand(b, generator=g) < 0.5
    centre = torch.rand(b, 2, generator=g) * torch.tensor([h, w])
    radius = _u(g, b, 2.0, 6.0)
    yy, xx = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    for k in range(b):
        x = torch.roll(out[k : k + 1], shifts=(int(shifts[k, 0]), int(shifts[k, 1])), dims=(2, 3))
        m = int(morph[k])
        if m > 0:
            x = F.max_pool2d(x, 2 * m + 1, stride=1, padding=m)
        elif m < 0:
            x = -F.max_pool2d(-x, 2 * -m + 1, stride=1, padding=-m)
        if float(sigma[k]) > 0.3:
            s = float(sigma[k])
            size = 2 * int(3 * s) + 1
            x = gaussian_blur2d(x, (size, size), (s, s), border_type="replicate")
        if bool(blob[k]):
            d2 = (yy - centre[k, 0]) ** 2 + (xx - centre[k, 1]) ** 2
            x = torch.maximum(x, (d2 <= float(radius[k]) ** 2).float()[None, None] * 0.8)
        out[k : k + 1] = x * float(contrast[k]) + float(haze[k])
    return out.clamp(0.0, 1.0)


__all__ = ["perturbed_prior"]
