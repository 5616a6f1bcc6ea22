"""On-disk cache of clean renders, keyed by everything that changes a render.

Rendering is deterministic in (robot variant, model source, camera, resolution, poses), so each pose is rendered
once; backgrounds and corruptions are applied on the fly. A cache file is written atomically, so a killed run
never leaves a truncated cache behind.
"""

from __future__ import annotations

import hashlib
import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from selfmodel.atomic import atomic_write_bytes

CACHE_VERSION = 1


@dataclass
class RenderSet:
    """Clean renders of one split.

    Attributes:
        q: (N, 4) float32 joint angles.
        rgb: (N, H, W, 3) uint8 images on the white background.
        robot_mask: (N, H, W) bool, movable links.
        geometry_mask: (N, H, W) bool, robot and base (what a background must not cover).
        ee: (N, 3) float32 end-effector positions.
    """

    q: np.ndarray
    rgb: np.ndarray
    robot_mask: np.ndarray
    geometry_mask: np.ndarray
    ee: np.ndarray

    def __len__(self) -> int:
        return len(self.q)

    def to_bytes(self) -> bytes:
        buf = io.BytesIO()
        np.savez(
            buf,
            q=self.q,
            rgb=self.rgb,
            robot_mask=np.packbits(self.robot_mask, axis=-1),
            geometry_mask=np.packbits(self.geometry_mask, axis=-1),
            ee=self.ee,
            width=np.array(self.rgb.shape[2]),
        )
        return buf.getvalue()

    @classmethod
    def from_file(cls, path: Path) -> RenderSet:
        with np.load(path) as z:
            w = int(z["width"])
            return cls(
                q=z["q"],
                rgb=z["rgb"],
                robot_mask=np.unpackbits(z["robot_mask"], axis=-1, count=w).astype(bool),
                geometry_mask=np.unpackbits(z["geometry_mask"], axis=-1, count=w).astype(bool),
                ee=z["ee"],
            )


def cache_key(spec: dict) -> str:
    """A short stable hash of a JSON-serialisable description of the renders."""
    blob = json.dumps({"version": CACHE_VERSION, **spec}, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def load_or_build(cache_dir: str | Path | None, spec: dict, build) -> tuple[RenderSet, bool]:
    """Load the renders described by ``spec`` from the cache, or ``build()`` and store them.

    Returns:
        (renders, built): ``built`` is False when the cache was reused.
    """
    if cache_dir is None:
        return build(), True
    path = Path(cache_dir) / f"renders-{cache_key(spec)}.npz"
    if path.exists():
        try:
            return RenderSet.from_file(path), False
        except (OSError, ValueError, KeyError) as err:
            # A corrupt cache is not the user's data: rebuild it rather than fail.
            print(f"warning: render cache {path} is unreadable ({err}); rendering again")
    renders = build()
    atomic_write_bytes(path, renders.to_bytes())
    (path.with_suffix(".json")).write_text(json.dumps(spec, indent=2, sort_keys=True, default=str))
    return renders, True
