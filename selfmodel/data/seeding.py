"""Per-sample random streams: the same (seed, split, index, epoch) always gives the same noise."""

from __future__ import annotations

import hashlib

import torch

SPLITS = {"train": 0, "val": 1, "test": 2}


def sample_seed(seed: int, split: str, index: int, epoch: int = 0, stream: int = 0) -> int:
    """A 63-bit seed mixing every coordinate of a sample (hash-based, so nearby seeds do not correlate)."""
    h = hashlib.blake2b(f"{seed}/{SPLITS[split]}/{index}/{epoch}/{stream}".encode(), digest_size=8)
    return int.from_bytes(h.digest(), "little") & ((1 << 63) - 1)


def sample_generator(seed: int, split: str, index: int, epoch: int = 0, stream: int = 0) -> torch.Generator:
    g = torch.Generator()
    g.manual_seed(sample_seed(seed, split, index, epoch, stream))
    return g
