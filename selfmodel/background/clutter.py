"""Procedural clutter families: pure functions ``family(generator, height, width) -> (3, H, W)`` in [0, 1].

Each family is a random scene drawn from an explicit ``torch.Generator``. They are built from a few
primitives (smooth fractal noise, painted ellipses, rectangles and thick line segments, stripes) so that the
learned segmenter sees the statistics that break colour thresholding: dark regions and thin dark strokes
like the arm's links, saturated colour, natural-looking texture and hard edges.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
import torch.nn.functional as F
from kornia.filters import gaussian_blur2d


def _u(g: torch.Generator, *shape: int, low: float = 0.0, high: float = 1.0) -> torch.Tensor:
    return low + (high - low) * torch.rand(shape, generator=g)


def _randint(g: torch.Generator, low: int, high: int) -> int:
    """Integer in [low, high] inclusive."""
    return int(torch.randint(low, high + 1, (1,), generator=g))


def _grid(height: int, width: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Pixel-centre coordinates (y, x), each (H, W), in units of the image height."""
    ys = (torch.arange(height, dtype=torch.float32) + 0.5) / height
    xs = (torch.arange(width, dtype=torch.float32) + 0.5) / height
    return torch.meshgrid(ys, xs, indexing="ij")


def hsv_to_rgb(hsv: torch.Tensor) -> torch.Tensor:
    """(..., 3) HSV in [0, 1] to (..., 3) RGB in [0, 1]."""
    h, s, v = hsv.unbind(-1)
    k = torch.stack([(5 + h * 6) % 6, (3 + h * 6) % 6, (1 + h * 6) % 6], dim=-1)
    f = (torch.minimum(k, 4 - k)).clamp(0, 1)
    return v.unsqueeze(-1) - (v * s).unsqueeze(-1) * f


def random_colors(
    g: torch.Generator,
    n: int,
    hue: tuple[float, float] = (0.0, 1.0),
    sat: tuple[float, float] = (0.0, 1.0),
    val: tuple[float, float] = (0.0, 1.0),
) -> torch.Tensor:
    """(n, 3) RGB colours drawn uniformly in an HSV box (hue wraps around)."""
    hsv = torch.stack(
        [
            _u(g, n, low=hue[0], high=hue[1]) % 1.0,
            _u(g, n, low=sat[0], high=sat[1]),
            _u(g, n, low=val[0], high=val[1]),
        ],
        dim=-1,
    )
    return hsv_to_rgb(hsv)


def smooth_noise(
    g: torch.Generator,
    channels: int,
    height: int,
    width: int,
    octaves: int = 4,
    base_cells: int = 3,
    persistence: float = 0.55,
) -> torch.Tensor:
    """Fractal value noise, (channels, H, W), roughly zero-mean with unit-ish amplitude."""
    out = torch.zeros(channels, height, width)
    amp, total = 1.0, 0.0
    for o in range(octaves):
        cells = base_cells * 2**o
        low = torch.randn(1, channels, cells + 1, cells + 1, generator=g)
        out += amp * F.interpolate(low, size=(height, width), mode="bicubic", align_corners=True)[0]
        total += amp
        amp *= persistence
    return out / total


def paint(
    base: torch.Tensor,
    masks: torch.Tensor,
    colors: torch.Tensor,
    texture: torch.Tensor | None = None,
    gain: torch.Tensor | None = None,
) -> torch.Tensor:
    """Painter's algorithm: shape i (later on top) covers the base with colour i.

    Args:
        base: (3, H, W); masks: (n, H, W) bool; colors: (n, 3).
        texture: optional (H, W) zero-mean field; shape i gets colour_i * (1 + gain_i * texture).
        gain: (n,) texture strength per shape (required with ``texture``).
    """
    n = masks.shape[0]
    if n == 0:
        return base
    top = torch.full(base.shape[1:], -1, dtype=torch.long)
    for i in range(n):
        top[masks[i]] = i
    covered = top >= 0
    top = top.clamp(min=0)
    painted = colors[top].permute(2, 0, 1)
    if texture is not None and gain is not None:
        painted = painted * (1 + gain[top] * texture).unsqueeze(0)
    return torch.where(covered.unsqueeze(0), painted, base)


def _box(cy: float, cx: float, r: float, height: int, width: int) -> tuple[int, int, int, int] | None:
    """Pixel bounds [y0, y1) x [x0, x1) of a square of half-side r (pixels) around (cy, cx), or None."""
    y0, y1 = max(0, math.floor(cy - r)), min(height, math.ceil(cy + r) + 1)
    x0, x1 = max(0, math.floor(cx - r)), min(width, math.ceil(cx + r) + 1)
    return (y0, y1, x0, x1) if y0 < y1 and x0 < x1 else None


def ellipse_masks(
    g: torch.Generator,
    n: int,
    height: int,
    width: int,
    radius: tuple[float, float],
    aspect: tuple[float, float] = (1.0, 1.0),
    square: bool = False,
) -> torch.Tensor:
    """(n, H, W) masks of rotated ellipses (or rectangles when ``square``); radii in units of H."""
    cy = _u(g, n, low=-0.1, high=1.1) * height
    cx = _u(g, n, low=-0.1, high=1.1) * width
    ra = _u(g, n, low=radius[0], high=radius[1]) * height
    rb = ra * _u(g, n, low=aspect[0], high=aspect[1])
    th = _u(g, n, high=math.pi)
    masks = torch.zeros(n, height, width, dtype=torch.bool)
    for i in range(n):
        box = _box(float(cy[i]), float(cx[i]), float(ra[i]) * (1.5 if square else 1.0), height, width)
        if box is None:
            continue
        y0, y1, x0, x1 = box
        dy = (torch.arange(y0, y1, dtype=torch.float32) + 0.5 - cy[i]).view(-1, 1)
        dx = (torch.arange(x0, x1, dtype=torch.float32) + 0.5 - cx[i]).view(1, -1)
        c, s = torch.cos(th[i]), torch.sin(th[i])
        u = (dx * c + dy * s) / ra[i]
        v = (-dx * s + dy * c) / rb[i]
        masks[i, y0:y1, x0:x1] = (torch.maximum(u.abs(), v.abs()) <= 1) if square else (u * u + v * v <= 1)
    return masks


def segment_masks(
    p0: torch.Tensor, p1: torch.Tensor, half_width: torch.Tensor, height: int, width: int
) -> torch.Tensor:
    """(n, H, W) masks of thick line segments; p0, p1: (n, 2) (y, x) in pixels; half_width: (n,) pixels."""
    n = p0.shape[0]
    masks = torch.zeros(n, height, width, dtype=torch.bool)
    for i in range(n):
        lo, hi = torch.minimum(p0[i], p1[i]), torch.maximum(p0[i], p1[i])
        hw = float(half_width[i])
        y0, y1 = max(0, math.floor(lo[0] - hw)), min(height, math.ceil(hi[0] + hw) + 1)
        x0, x1 = max(0, math.floor(lo[1] - hw)), min(width, math.ceil(hi[1] + hw) + 1)
        if y0 >= y1 or x0 >= x1:
            continue
        py = (torch.arange(y0, y1, dtype=torch.float32) + 0.5 - p0[i, 0]).view(-1, 1)
        px = (torch.arange(x0, x1, dtype=torch.float32) + 0.5 - p0[i, 1]).view(1, -1)
        d = p1[i] - p0[i]
        t = ((py * d[0] + px * d[1]) / (d * d).sum().clamp(min=1e-6)).clamp(0, 1)
        ey, ex = py - t * d[0], px - t * d[1]
        masks[i, y0:y1, x0:x1] = ey * ey + ex * ex <= hw**2
    return masks


def random_segments(
    g: torch.Generator,
    n: int,
    height: int,
    width: int,
    length: tuple[float, float],
    half_width: tuple[float, float],
) -> torch.Tensor:
    """(n, H, W) masks of randomly placed thick segments; length in units of H, half-width in pixels."""
    p0 = torch.stack([_u(g, n, high=height), _u(g, n, high=width)], dim=-1)
    ang = _u(g, n, high=2 * math.pi)
    ln = _u(g, n, low=length[0], high=length[1]) * height
    p1 = p0 + torch.stack([torch.sin(ang), torch.cos(ang)], dim=-1) * ln.unsqueeze(-1)
    return segment_masks(p0, p1, _u(g, n, low=half_width[0], high=half_width[1]), height, width)


def random_cables(g: torch.Generator, n: int, height: int, width: int) -> torch.Tensor:
    """(n, H, W) masks of thin wavy polylines (cables, branches, railings)."""
    masks = []
    for _ in range(n):
        k = _randint(g, 3, 6)
        start = torch.stack([_u(g, 1, high=height), _u(g, 1, high=width)], dim=-1)
        steps = torch.randn(k, 2, generator=g) * 0.25 * height
        pts = torch.cat([start, start + steps.cumsum(dim=0)], dim=0)
        hw = torch.full((k,), float(_u(g, 1, low=0.7, high=2.5)))
        masks.append(segment_masks(pts[:-1], pts[1:], hw, height, width).any(dim=0))
    return torch.stack(masks) if masks else torch.zeros(0, height, width, dtype=torch.bool)


def _shade(g: torch.Generator, img: torch.Tensor, strength: float) -> torch.Tensor:
    """Multiply by a smooth illumination field 1 + strength * noise."""
    field = smooth_noise(g, 1, img.shape[1], img.shape[2], octaves=2, base_cells=2)
    return img * (1 + strength * field)


def _texture(g: torch.Generator, n: int, height: int, width: int, amount: float) -> dict[str, torch.Tensor]:
    """Keyword arguments for :func:`paint`: a fine shared texture and per-shape gains in [0, amount]."""
    return {
        "texture": smooth_noise(g, 1, height, width, octaves=3, base_cells=8)[0],
        "gain": _u(g, n, high=amount),
    }


def foliage(g: torch.Generator, height: int, width: int) -> torch.Tensor:
    """Dead-leaves scene of leaf-shaped ellipses in greens, yellows and browns, dark gaps between them."""
    base = random_colors(g, 1, hue=(0.15, 0.4), sat=(0.4, 0.9), val=(0.05, 0.3))[0]
    img = base.view(3, 1, 1) * (1 + 0.5 * smooth_noise(g, 1, height, width))
    n = _randint(g, 40, 130)
    autumn = float(_u(g, 1)) < 0.3
    hue = (0.0, 0.17) if autumn else (0.12, 0.42)
    colors = random_colors(g, n, hue=hue, sat=(0.3, 1.0), val=(0.1, 1.0))
    masks = ellipse_masks(g, n, height, width, radius=(0.02, 0.14), aspect=(0.25, 0.7))
    img = paint(img, masks, colors, **_texture(g, colors.shape[0], height, width, 0.4))
    return _shade(g, img, 0.35)


def blobs(g: torch.Generator, height: int, width: int) -> torch.Tensor:
    """Blobs of saturated colour on a smooth colourful base."""
    img = random_colors(g, 1, sat=(0.6, 1.0), val=(0.4, 1.0))[0].view(3, 1, 1) + 0.3 * smooth_noise(
        g, 3, height, width
    )
    n = _randint(g, 5, 40)
    colors = random_colors(g, n, sat=(0.7, 1.0), val=(0.35, 1.0))
    masks = ellipse_masks(g, n, height, width, radius=(0.04, 0.3), aspect=(0.4, 1.0))
    # irregular outlines: threshold a noise field inside some blobs
    ragged = smooth_noise(g, 1, height, width, octaves=3, base_cells=4)[0] > -0.2
    keep = (_u(g, n) < 0.5).view(n, 1, 1)
    masks = torch.where(keep, masks & ragged, masks)
    return paint(img, masks, colors, **_texture(g, colors.shape[0], height, width, 0.2))


def dark(g: torch.Generator, height: int, width: int) -> torch.Tensor:
    """Dark objects whose colours overlap the arm's: black/grey rods, boxes, discs and bird-like ellipses."""
    img = random_colors(g, 1, sat=(0.0, 0.5), val=(0.3, 1.0))[0].view(3, 1, 1) * (
        1 + 0.3 * smooth_noise(g, 3, height, width)
    )
    kinds = [
        ellipse_masks(g, _randint(g, 2, 10), height, width, radius=(0.04, 0.2), aspect=(0.4, 1.0)),
        ellipse_masks(
            g, _randint(g, 1, 8), height, width, radius=(0.03, 0.25), aspect=(0.2, 1.0), square=True
        ),
        random_segments(g, _randint(g, 2, 12), height, width, length=(0.1, 0.5), half_width=(0.8, 3.5)),
        random_cables(g, _randint(g, 0, 4), height, width),
    ]
    masks = torch.cat(kinds, dim=0)
    perm = torch.randperm(masks.shape[0], generator=g)
    n = masks.shape[0]
    colors = random_colors(g, n, sat=(0.0, 0.35), val=(0.0, 0.4))
    bright = _u(g, n) < 0.25  # a few mid-grey objects (grey pigeons)
    colors = torch.where(bright.unsqueeze(-1), random_colors(g, n, sat=(0.0, 0.2), val=(0.35, 0.7)), colors)
    img = paint(img, masks[perm], colors, **_texture(g, colors.shape[0], height, width, 0.3))
    return _shade(g, img, 0.25)


def lab(g: torch.Generator, height: int, width: int) -> torch.Tensor:
    """Lab bench: a wall, a textured bench top, boxes, monitors, bottles, shelves and dark cables."""
    y, x = _grid(height, width)
    horizon = float(_u(g, 1, low=0.3, high=0.85))
    wall = random_colors(g, 1, sat=(0.0, 0.3), val=(0.5, 1.0))[0].view(3, 1, 1) * (
        1 + 0.1 * smooth_noise(g, 1, height, width)
    )
    wood = float(_u(g, 1)) < 0.5
    bench_col = random_colors(g, 1, hue=(0.05, 0.12) if wood else (0.0, 1.0), sat=(0.1, 0.7), val=(0.2, 0.9))[
        0
    ]
    grain = torch.sin(x * float(_u(g, 1, low=20, high=120)) + 3 * smooth_noise(g, 1, height, width)[0])
    bench = bench_col.view(3, 1, 1) * (1 + (0.25 if wood else 0.05) * grain)
    img = torch.where((y > horizon).unsqueeze(0), bench, wall)
    n = _randint(g, 3, 18)
    colors = random_colors(g, n, sat=(0.0, 0.9), val=(0.0, 1.0))
    dark_share = _u(g, n) < 0.4  # monitors, black boxes, tool handles
    colors = torch.where(dark_share.unsqueeze(-1), colors * 0.2, colors)
    masks = ellipse_masks(g, n, height, width, radius=(0.03, 0.25), aspect=(0.2, 1.0), square=True)
    img = paint(img, masks, colors, **_texture(g, colors.shape[0], height, width, 0.15))
    nb = _randint(g, 0, 5)  # bottles: tall rounded rectangles
    if nb:
        masks = ellipse_masks(g, nb, height, width, radius=(0.05, 0.15), aspect=(0.15, 0.35))
        img = paint(img, masks, random_colors(g, nb, sat=(0.0, 1.0), val=(0.1, 1.0)))
    nc = _randint(g, 0, 5)
    if nc:
        img = paint(img, random_cables(g, nc, height, width), random_colors(g, nc, val=(0.0, 0.35)))
    return _shade(g, img, 0.3)


def stripes(g: torch.Generator, height: int, width: int) -> torch.Tensor:
    """Linear/radial gradients, stripes and checkerboards in random colours (some dark)."""
    y, x = _grid(height, width)
    c = random_colors(g, 4, sat=(0.0, 1.0), val=(0.0, 1.0)).view(4, 3, 1, 1)
    th = float(_u(g, 1, high=2 * math.pi))
    proj = x * math.cos(th) + y * math.sin(th)
    kind = _randint(g, 0, 3)
    if kind == 0:  # gradient
        t = (proj - proj.min()) / (proj.max() - proj.min() + 1e-6)
        img = c[0] * (1 - t) + c[1] * t
    elif kind == 1:  # radial gradient
        cy, cx = (float(v) for v in _u(g, 2))
        t = (((y - cy) ** 2 + (x - cx) ** 2).sqrt() * float(_u(g, 1, low=1, high=3))).clamp(0, 1)
        img = c[0] * (1 - t) + c[1] * t
    else:
        freq = float(_u(g, 1, low=3, high=40))
        wave = torch.sin(2 * math.pi * freq * proj)
        if kind == 3:  # checkerboard
            wave = wave * torch.sin(2 * math.pi * freq * (-x * math.sin(th) + y * math.cos(th)))
        duty = float(_u(g, 1, low=-0.6, high=0.6))
        soft = float(_u(g, 1, low=0.02, high=0.5))
        t = torch.sigmoid((wave - duty) / soft)
        img = c[0] * (1 - t) + c[1] * t
    if float(_u(g, 1)) < 0.5:  # a second gradient layer tinting the first
        t = (y if float(_u(g, 1)) < 0.5 else x / x.max()).unsqueeze(0)
        img = img * (0.6 + 0.4 * (c[2] * (1 - t) + c[3] * t))
    return img


def fractal(g: torch.Generator, height: int, width: int) -> torch.Tensor:
    """Natural-image-like 1/f colour texture (clouds, rock, bark, gravel) with a random colour map."""
    octaves = _randint(g, 3, 6)
    n = smooth_noise(
        g,
        3,
        height,
        width,
        octaves=octaves,
        base_cells=_randint(g, 2, 6),
        persistence=float(_u(g, 1, low=0.4, high=0.8)),
    )
    mix = torch.randn(3, 3, generator=g) * 0.3 + torch.eye(3) * float(_u(g, 1, low=0.0, high=1.0))
    n = torch.einsum("ij,jhw->ihw", mix, n)
    mean = random_colors(g, 1, sat=(0.0, 0.8), val=(0.1, 0.9))[0].view(3, 1, 1)
    return mean + float(_u(g, 1, low=0.3, high=1.2)) * n


FAMILIES: dict[str, Callable[[torch.Generator, int, int], torch.Tensor]] = {
    "foliage": foliage,
    "blobs": blobs,
    "dark": dark,
    "lab": lab,
    "stripes": stripes,
    "fractal": fractal,
}


def finish(g: torch.Generator, img: torch.Tensor, blur_prob: float = 0.3) -> torch.Tensor:
    """Common post-processing: random gain/gamma and an optional depth-of-field blur; clamps to [0, 1]."""
    img = img.clamp(0, 1)
    gamma = float(torch.exp(_u(g, 1, low=-0.4, high=0.4)))
    img = img.pow(gamma) * float(_u(g, 1, low=0.7, high=1.15))
    if float(_u(g, 1)) < blur_prob:
        sigma = float(_u(g, 1, low=0.5, high=1.5))
        img = gaussian_blur2d(img[None], (7, 7), (sigma, sigma), border_type="replicate")[0]  # 7 taps, r = 3
    return img.clamp(0, 1)
