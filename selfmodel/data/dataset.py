"""A dataset over clean renders that composites a background and corrupts each frame on the fly.

Every random choice of sample i in epoch e comes from its own generator (seed, split, i, e), so a test set is
identical across runs and machines, and the training set sees fresh backgrounds and noise every epoch. With
``fresh_each_epoch=False`` every epoch gets epoch 0's frames instead: a fixed set of corrupted images, as in
FFKSM and the paper, where each image is corrupted once; those frames are then made once and kept in memory.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import torch
from torch import nn
from torch.utils.data import Dataset, Sampler

from selfmodel.base.finite import check_finite
from selfmodel.data.cache import RenderSet
from selfmodel.data.seeding import sample_generator

# Index of each corruption in selfmodel.corrupt.noise.CORRUPTIONS (kept here so data does not import the filters).
CORRUPTION_CODES = {"none": 0, "blur": 1, "sp": 2, "gauss": 3}
BACKGROUND_STREAM, NOISE_STREAM, REFERENCE_STREAM, REFERENCE_NOISE_STREAM, PLATE_STREAM = 0, 1, 2, 3, 4


class EpochSampler(Sampler):
    """Yields (index, epoch) pairs; shuffled per epoch from the seed when ``shuffle``.

    Lightning calls ``set_epoch`` at the start of every training epoch.
    """

    def __init__(self, n: int, shuffle: bool, seed: int) -> None:
        self.n, self.shuffle, self.seed, self.epoch = n, shuffle, seed, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.n

    def __iter__(self) -> Iterator[tuple[int, int]]:
        if self.shuffle:
            g = torch.Generator().manual_seed(self.seed * 1000 + self.epoch)
            order = torch.randperm(self.n, generator=g).tolist()
        else:
            order = range(self.n)
        for i in order:
            yield (i, self.epoch if self.shuffle else 0)


class CompositedDataset(Dataset):
    """Samples of the architecture's sample dict from a :class:`RenderSet`.

    Args:
        renders: the clean renders of one split.
        split: ``train``, ``val`` or ``test`` (enters the per-sample seed).
        background: object with ``sample(generator, H, W) -> (3, H, W)``; None keeps the white background.
        noise: module ``noise(x, generator)`` on (1, 3, H, W); None leaves frames clean.
        paste: (N,) bool, the frames ``background`` is pasted behind (None: every frame); the others keep their
            rendered background (a scene). With a motion cue a reference frame follows its own entry.
        motion_cue: also return ``reference``, the same scene with the arm in another pose.
        plates: the recording cue: one or more versions of every frame's background plate
            (:mod:`selfmodel.background.plate`), each ``(plate (N, H, W, 3) uint8, support (N, H, W) uint8)``;
            a sample returns ``plate`` (3, H, W) and ``plate_support`` (1, H, W) in [0, 1] of one version, drawn
            per sample and epoch in training (``random_plate``), the first otherwise.
        fresh_each_epoch: False: every epoch returns epoch 0's sample, made once and then kept in this object
            (about 0.3 MB per sample at 100 px; with ``num_workers > 0`` each worker keeps its own copy for
            one epoch, so keeping pays off only in the main process, the default).
    """

    def __init__(
        self,
        renders: RenderSet,
        split: str,
        seed: int,
        background=None,
        noise: nn.Module | None = None,
        motion_cue: bool = False,
        fresh_each_epoch: bool = True,
        paste: np.ndarray | None = None,
        plates: list[tuple[np.ndarray, np.ndarray]] | None = None,
        random_plate: bool = False,
    ) -> None:
        if paste is not None and len(paste) != len(renders):
            raise ValueError(f"paste has {len(paste)} entries for {len(renders)} frames")
        self.paste = None if paste is None else np.asarray(paste, dtype=bool)
        self.renders, self.split, self.seed = renders, split, seed
        self.background, self.noise, self.motion_cue = background, noise, motion_cue
        self.fresh_each_epoch = fresh_each_epoch
        for plate, support in plates or []:
            if plate.shape != renders.rgb.shape or support.shape != renders.rgb.shape[:3]:
                raise ValueError(f"plates {plate.shape} / {support.shape} must match the frames {renders.rgb.shape}")
        self.plates, self.random_plate = list(plates or []), random_plate
        self._kept: dict[int, dict] = {}

    def __len__(self) -> int:
        return len(self.renders)

    def _frame(self, j: int, bg: torch.Tensor | None) -> torch.Tensor:
        rgb = torch.from_numpy(np.ascontiguousarray(self.renders.rgb[j])).permute(2, 0, 1).float() / 255.0
        if bg is None or (self.paste is not None and not self.paste[j]):
            return rgb
        geom = torch.from_numpy(self.renders.geometry_mask[j])[None]
        return torch.where(geom, rgb, bg)

    def _corrupt(self, x: torch.Tensor, g: torch.Generator) -> tuple[torch.Tensor, int]:
        """The corrupted frame and the index (into ``selfmodel.corrupt.noise.CORRUPTIONS``) of what was applied."""
        if self.noise is None:
            return x, 0
        if hasattr(self.noise, "sample"):  # a corruption drawn per sample reports what it drew
            out = self.noise.sample(x[None], generator=g)
            return check_finite("corruption", out.image[0]).clamp(0.0, 1.0), int(out.kind[0])
        kind = getattr(self.noise, "kind", "none")
        out = check_finite("corruption", self.noise(x[None], generator=g)[0])
        return out.clamp(0.0, 1.0), CORRUPTION_CODES.get(kind, -1)

    def __getitem__(self, item: int | tuple[int, int]) -> dict:
        i, epoch = item if isinstance(item, tuple) else (item, 0)
        if self.fresh_each_epoch:
            return self._make(i, epoch)
        if i not in self._kept:
            self._kept[i] = self._make(i, 0)
        return dict(self._kept[i])

    def _make(self, i: int, epoch: int) -> dict:
        gen = lambda stream: sample_generator(self.seed, self.split, i, epoch, stream)  # noqa: E731
        h, w = self.renders.rgb.shape[1:3]
        bg = None
        if self.background is not None:
            bg = check_finite("background", self.background.sample(gen(BACKGROUND_STREAM), h, w).float())
        clean = self._frame(i, bg)
        image, noise_kind = self._corrupt(clean, gen(NOISE_STREAM))
        sample = {
            "q": torch.from_numpy(self.renders.q[i]).float(),
            "image": image,
            "noise_kind": noise_kind,
            "clean": clean,
            "mask": torch.from_numpy(self.renders.robot_mask[i])[None].float(),
            "ee": torch.from_numpy(self.renders.ee[i]).float(),
            "index": i,
            "epoch": epoch,
        }
        if self.renders.body_mask is not None:  # scenes: the links' whole silhouette beside their visible pixels
            sample["body"] = torch.from_numpy(self.renders.body_mask[i])[None].float()
        if self.plates:
            v = int(torch.randint(len(self.plates), (1,), generator=gen(PLATE_STREAM))) if self.random_plate else 0
            plate, support = self.plates[v]
            sample["plate"] = torch.from_numpy(np.ascontiguousarray(plate[i])).permute(2, 0, 1).float() / 255.0
            sample["plate_support"] = torch.from_numpy(support[i])[None].float() / 255.0
        if self.motion_cue:
            n = len(self.renders)
            j = (i + 1 + int(torch.randint(0, max(n - 1, 1), (1,), generator=gen(REFERENCE_STREAM)))) % n
            sample["reference"] = self._corrupt(self._frame(j, bg), gen(REFERENCE_NOISE_STREAM))[0]
        return sample
