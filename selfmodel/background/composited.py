"""Backgrounds composited behind the rendered robot (config group ``background``).

Every background object has ``sample(generator, height, width) -> (3, H, W)`` float in [0, 1] and a ``name``.
:func:`composite` puts the rendered foreground (robot + white base) in front of it, pixel-exact.

- :class:`WhiteBackground`: FFKSM's plain white wall.
- :class:`ProceduralBackground`: clutter families from :mod:`selfmodel.background.clutter`, a family drawn per
  sample
  from a chosen subset; ``seed_offset`` separates training and evaluation streams.
- :class:`ImageFolderBackground`: random crops of the user's photographs, resized to the render size.
- :class:`SamplePhotoBackground`: the same from scikit-image's bundled photographs (held-out testing only).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from selfmodel.background.clutter import FAMILIES, finish

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
_SEED_MIX = 0x9E3779B97F4A7C15


def composite(
    foreground: torch.Tensor, geometry_mask: torch.Tensor, background: torch.Tensor
) -> torch.Tensor:
    """Put the foreground in front of the background.

    Args:
        foreground: (3, H, W) or (B, 3, H, W) rendered RGB in [0, 1].
        geometry_mask: (1, H, W) or (B, 1, H, W), bool or {0, 1}: robot + base pixels.
        background: same shape as ``foreground``.

    Returns:
        Same shape: foreground where the mask is set (bit-exact), background elsewhere.
    """
    if foreground.shape != background.shape:
        raise ValueError(
            f"foreground {tuple(foreground.shape)} and background {tuple(background.shape)} differ"
        )
    if foreground.ndim not in (3, 4) or foreground.shape[-3] != 3:
        raise ValueError(f"expected (3, H, W) or (B, 3, H, W) images, got {tuple(foreground.shape)}")
    expected = (*foreground.shape[:-3], 1, *foreground.shape[-2:])
    if tuple(geometry_mask.shape) != expected:
        raise ValueError(f"geometry_mask must have shape {expected}, got {tuple(geometry_mask.shape)}")
    return torch.where(geometry_mask.bool(), foreground, background.to(foreground.dtype))


def _check_size(height: int, width: int) -> None:
    if height < 1 or width < 1:
        raise ValueError(f"background size must be positive, got {height}x{width}")


class WhiteBackground:
    """FFKSM's plain white background (``background=white``)."""

    name = "white"

    def __init__(self, value: float = 1.0) -> None:
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"background.value must be in [0, 1], got {value}")
        self.value = value

    def sample(self, generator: torch.Generator, height: int, width: int) -> torch.Tensor:
        _check_size(height, width)
        return torch.full((3, height, width), float(self.value))


class ProceduralBackground:
    """Procedural clutter (``background=clutter``), one family drawn per sample.

    Args:
        families: ``"mixed"`` (all families), one family name, or a list of names from
            :data:`selfmodel.background.clutter.FAMILIES` (foliage, blobs, dark, lab, stripes, fractal).
        seed_offset: mixed into every sample's seed, so that e.g. evaluation (offset 1) never draws the
            scenes that training (offset 0) draws from the same per-sample generator seeds.
        blur_prob: probability of a mild depth-of-field blur on a sample.
    """

    def __init__(
        self, families: str | Sequence[str] = "mixed", seed_offset: int = 0, blur_prob: float = 0.3
    ) -> None:
        if isinstance(families, str):
            names = list(FAMILIES) if families == "mixed" else [families]
        else:
            names = list(families)
        allowed = ", ".join(["mixed", *FAMILIES])
        if not names:
            raise ValueError(f"background.families is empty; allowed: {allowed}")
        for f in names:
            if f not in FAMILIES:
                raise ValueError(f"background.families: unknown family {f!r}; allowed: {allowed}")
        if not 0.0 <= blur_prob <= 1.0:
            raise ValueError(f"background.blur_prob must be in [0, 1], got {blur_prob}")
        self.families = names
        self.seed_offset = int(seed_offset)
        self.blur_prob = blur_prob
        self.name = names[0] if len(names) == 1 else "mixed"

    def sample_named(self, generator: torch.Generator, height: int, width: int) -> tuple[torch.Tensor, str]:
        """Like :meth:`sample`, also returning the family drawn."""
        _check_size(height, width)
        seed = int(torch.randint(0, 2**62, (1,), generator=generator))
        g = torch.Generator().manual_seed((seed + self.seed_offset * _SEED_MIX) % 2**63)
        family = self.families[int(torch.randint(len(self.families), (1,), generator=g))]
        img = FAMILIES[family](g, height, width)
        return finish(g, img, self.blur_prob), family

    def sample(self, generator: torch.Generator, height: int, width: int) -> torch.Tensor:
        return self.sample_named(generator, height, width)[0]


def load_image(path: str | os.PathLike) -> torch.Tensor:
    """Decode a PNG/JPEG to (3, H, W) uint8 RGB (grey replicated, alpha dropped, 16-bit scaled)."""
    arr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if arr is None or arr.size == 0:
        raise ValueError(f"background image {path} could not be decoded (PNG/JPEG expected)")
    if arr.dtype == np.uint16:
        arr = (arr // 257).astype(np.uint8)
    elif arr.dtype != np.uint8:
        raise ValueError(f"background image {path} has unsupported pixel type {arr.dtype}; 8/16-bit expected")
    if arr.ndim == 2:
        arr = np.repeat(arr[:, :, None], 3, axis=2)
    elif arr.shape[2] == 4:
        arr = cv2.cvtColor(arr, cv2.COLOR_BGRA2RGB)
    elif arr.shape[2] == 3:
        arr = cv2.cvtColor(arr, cv2.COLOR_BGR2RGB)
    else:
        raise ValueError(f"background image {path} has {arr.shape[2]} channels; 1, 3 or 4 expected")
    return torch.from_numpy(np.ascontiguousarray(arr)).permute(2, 0, 1).contiguous()


def random_crop(
    img: torch.Tensor,
    generator: torch.Generator,
    height: int,
    width: int,
    min_crop: float = 0.35,
    flip: bool = True,
) -> torch.Tensor:
    """Random crop of a (3, h, w) uint8 image with the aspect of (height, width), resized to it.

    The crop side is ``min_crop``..1 of the largest crop that fits; mirrored with probability 1/2 when
    ``flip``.
    Returns (3, height, width) float in [0, 1].
    """
    ih, iw = img.shape[1:]
    fit = min(ih / height, iw / width)
    scale = min_crop + (1 - min_crop) * float(torch.rand(1, generator=generator))
    ch = min(ih, max(1, round(height * fit * scale)))
    cw = min(iw, max(1, round(width * fit * scale)))
    top = int(torch.randint(ih - ch + 1, (1,), generator=generator))
    left = int(torch.randint(iw - cw + 1, (1,), generator=generator))
    crop = img[:, top : top + ch, left : left + cw].float().div(255).unsqueeze(0)
    out = F.interpolate(
        crop, size=(height, width), mode="bilinear", align_corners=False, antialias=ch > height or cw > width
    )[0]
    if flip and float(torch.rand(1, generator=generator)) < 0.5:
        out = out.flip(-1)
    return out.clamp(0, 1)


class _PhotoBackground:
    """Random crops from a list of decoded (3, h, w) uint8 photographs."""

    name = "images"
    images: list[torch.Tensor]

    def __init__(self, images: list[torch.Tensor], min_crop: float, flip: bool) -> None:
        if not 0.0 < min_crop <= 1.0:
            raise ValueError(f"background.min_crop must be in (0, 1], got {min_crop}")
        self.images, self.min_crop, self.flip = images, min_crop, flip

    def __len__(self) -> int:
        return len(self.images)

    def sample(self, generator: torch.Generator, height: int, width: int) -> torch.Tensor:
        _check_size(height, width)
        img = self.images[int(torch.randint(len(self.images), (1,), generator=generator))]
        return random_crop(img, generator, height, width, self.min_crop, self.flip)


class ImageFolderBackground(_PhotoBackground):
    """Random crops of photographs in a folder (``background=images background.dir=PATH``).

    Every PNG/JPEG in ``dir`` (and its subfolders when ``recursive``) is decoded once at construction; see
    :func:`random_crop` for how a sample is drawn.
    """

    def __init__(
        self, dir: str | os.PathLike | None, min_crop: float = 0.35, recursive: bool = True, flip: bool = True
    ) -> None:
        if dir is None or str(dir) in ("", "???"):
            raise ValueError(
                "background.dir is not set; pass background.dir=PATH to a folder of PNG/JPEG photos"
            )
        root = Path(dir).expanduser()
        if not root.is_dir():
            raise FileNotFoundError(f"background.dir {root} is not a folder")
        pattern = root.rglob("*") if recursive else root.glob("*")
        files = sorted(p for p in pattern if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise FileNotFoundError(f"background.dir {root} contains no PNG/JPEG images")
        self.dir, self.files = root, files
        super().__init__([load_image(p) for p in files], min_crop, flip)


# real photographs shipped inside scikit-image (no download): held-out test backgrounds, never for training.
# hubble_deep_field is left out: on a black sky the black arm is invisible to any segmenter.
SAMPLE_PHOTOS = (
    "astronaut",
    "coffee",
    "chelsea",
    "rocket",
    "coins",
    "camera",
    "stereo_motorcycle",
    "brick",
    "grass",
    "gravel",
    "immunohistochemistry",
    "moon",
    "clock",
    "page",
)


def sample_photo(name: str) -> torch.Tensor:
    """A scikit-image sample photograph as (3, H, W) uint8 RGB."""
    import skimage.data

    if name not in SAMPLE_PHOTOS:
        raise ValueError(f"unknown sample photo {name!r}; allowed: {', '.join(SAMPLE_PHOTOS)}")
    arr = getattr(skimage.data, name)()
    if isinstance(arr, tuple):  # stereo pairs: the left view
        arr = arr[0]
    arr = np.asarray(arr)
    if arr.ndim == 2:
        arr = np.repeat(arr[:, :, None], 3, axis=2)
    return (
        torch.from_numpy(np.ascontiguousarray(arr[:, :, :3].astype(np.uint8))).permute(2, 0, 1).contiguous()
    )


class SamplePhotoBackground(_PhotoBackground):
    """Crops of scikit-image's real sample photographs (``background=photos``): held-out tests only."""

    name = "photos"

    def __init__(
        self, names: Sequence[str] = SAMPLE_PHOTOS, min_crop: float = 0.35, flip: bool = True
    ) -> None:
        names = list(names)
        if not names:
            raise ValueError(f"background.names is empty; allowed: {', '.join(SAMPLE_PHOTOS)}")
        self.names = names
        super().__init__([sample_photo(n) for n in names], min_crop, flip)


def write_sample_photos(directory: str | os.PathLike, names: Sequence[str] = SAMPLE_PHOTOS) -> Path:
    """Write scikit-image's sample photographs as PNGs into ``directory`` (for ``background.dir``)."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    for n in names:
        arr = sample_photo(n).permute(1, 2, 0).numpy()
        cv2.imwrite(str(out / f"{n}.png"), cv2.cvtColor(arr, cv2.COLOR_RGB2BGR))
    return out
