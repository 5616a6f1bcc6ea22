"""On-disk cache of clean renders, keyed by everything that changes a render, and verified on every load.

Rendering is deterministic in (robot variant, model source, camera, resolution, poses), so each pose is rendered
once; backgrounds and corruptions are applied on the fly. A cache file is written atomically, so a killed run
never leaves a truncated cache behind; a temporary file a kill left behind is removed by the next load.

Before rendering, :func:`check_capacity` compares what the renders will take with what there is: the cache
file of every split not yet cached against the free space of the cache's disk, and every split's frames against
the memory available; a render that cannot fit is refused in one line naming the keys to change, instead of
rendering until the disk or the memory is full.

A cache file is not trusted on load: it must be readable (a truncated or bit-flipped zip fails here, whatever
the exception), carry the key of the spec it is loaded for (a valid file of another split copied over it is
refused), hold as many poses as the spec and images of the spec's resolution, and its arrays must hash to the
digest stored in it. A file that fails any check is rendered again, once, with a one-line warning naming why.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import shutil
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from selfmodel.base.atomic import atomic_write_bytes, atomic_write_text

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
        body_mask: (N, H, W) bool or None: the movable links' whole silhouette where something may cover them
            (a scene's objects in front, its table), so that ``robot_mask`` holds only their visible pixels;
            None where the two are the same (:meth:`body`).
        recording: (N,) int32 or None: which recording each frame belongs to (frames of one recording share
            one scene and camera and are consecutive in time; :mod:`selfmodel.background.recording`); None:
            every frame on its own.
    """

    q: np.ndarray
    rgb: np.ndarray
    robot_mask: np.ndarray
    geometry_mask: np.ndarray
    ee: np.ndarray
    body_mask: np.ndarray | None = None
    recording: np.ndarray | None = None

    def body(self) -> np.ndarray:
        """(N, H, W) bool: the movable links' whole silhouette (``body_mask``, else ``robot_mask``)."""
        return self.robot_mask if self.body_mask is None else self.body_mask

    def __len__(self) -> int:
        return len(self.q)

    def digest(self) -> str:
        """A content hash of every array (BLAKE2b over shapes, dtypes and bytes)."""
        h = hashlib.blake2b(digest_size=16)
        arrays = [self.q, self.rgb, self.robot_mask, self.geometry_mask, self.ee]
        optional = [a for a in (self.body_mask, self.recording) if a is not None]
        for a in arrays + optional:
            a = np.ascontiguousarray(a)
            h.update(f"{a.dtype.str}{a.shape}".encode())
            h.update(a.data)
        return h.hexdigest()

    def to_bytes(self, key: str = "") -> bytes:
        """The npz bytes, with the spec ``key`` it was rendered for and the :meth:`digest` of its arrays."""
        buf = io.BytesIO()
        np.savez(
            buf,
            q=self.q,
            rgb=self.rgb,
            robot_mask=np.packbits(self.robot_mask, axis=-1),
            geometry_mask=np.packbits(self.geometry_mask, axis=-1),
            ee=self.ee,
            **({} if self.body_mask is None else {"body_mask": np.packbits(self.body_mask, axis=-1)}),
            **({} if self.recording is None else {"recording": self.recording}),
            width=np.array(self.rgb.shape[2]),
            spec_key=np.array(key),
            digest=np.array(self.digest()),
        )
        return buf.getvalue()

    @classmethod
    def from_file(cls, path: Path) -> RenderSet:
        return _read(path)[0]


class CacheInvalidError(ValueError):
    """A cache file that cannot serve the spec it was looked up for (the message says why)."""


def _read(path: Path) -> tuple[RenderSet, str | None, str | None]:
    """(renders, stored spec key, stored digest); the key and digest are None in files of older versions."""
    with np.load(path, allow_pickle=False) as z:
        w = int(z["width"])
        renders = RenderSet(
            q=z["q"],
            rgb=z["rgb"],
            robot_mask=np.unpackbits(z["robot_mask"], axis=-1, count=w).astype(bool),
            geometry_mask=np.unpackbits(z["geometry_mask"], axis=-1, count=w).astype(bool),
            ee=z["ee"],
            body_mask=np.unpackbits(z["body_mask"], axis=-1, count=w).astype(bool) if "body_mask" in z.files else None,
            recording=z["recording"] if "recording" in z.files else None,
        )
        key = str(z["spec_key"]) if "spec_key" in z.files else None
        digest = str(z["digest"]) if "digest" in z.files else None
    return renders, key, digest


def check_renders(renders: RenderSet, spec: dict) -> None:
    """Raise :class:`CacheInvalidError` unless ``renders`` has the spec's pose count and resolution and consistent
    array shapes (the spec's ``count`` and ``resolution`` are checked when it has them)."""
    n = len(renders.q)
    count, res = spec.get("count"), spec.get("resolution")
    if count is not None and n != int(count):
        raise CacheInvalidError(f"it holds {n} poses, the spec asks for {count}")
    if renders.q.ndim != 2:
        raise CacheInvalidError(f"its joint angles have shape {renders.q.shape}, expected (N, joints)")
    rgb = renders.rgb
    if rgb.ndim != 4 or rgb.shape[0] != n or rgb.shape[3] != 3 or rgb.dtype != np.uint8:
        raise CacheInvalidError(f"its images have shape {rgb.shape} ({rgb.dtype}), expected ({n}, H, W, 3) uint8")
    if res is not None and rgb.shape[1:3] != (int(res), int(res)):
        raise CacheInvalidError(f"its images are {rgb.shape[1]}x{rgb.shape[2]}, the spec asks for {res}x{res}")
    for name in ("robot_mask", "geometry_mask", "body_mask"):
        m = getattr(renders, name)
        if m is None:
            continue
        if m.shape != renders.rgb.shape[:3]:
            raise CacheInvalidError(f"its {name} has shape {m.shape}, expected {renders.rgb.shape[:3]}")
    if spec.get("scene") is not None and renders.body_mask is None:
        raise CacheInvalidError("it holds scene frames without the links' body masks (an older version's file)")
    if renders.recording is not None and renders.recording.shape != (n,):
        raise CacheInvalidError(f"its recording ids have shape {renders.recording.shape}, expected ({n},)")
    scene = spec.get("scene")
    if isinstance(scene, dict) and scene.get("recording_frames") and renders.recording is None:
        raise CacheInvalidError("it holds scene frames without their recording ids")
    if renders.ee.shape != (n, 3):
        raise CacheInvalidError(f"its end-effector positions have shape {renders.ee.shape}, expected ({n}, 3)")
    if not (np.isfinite(renders.q).all() and np.isfinite(renders.ee).all()):
        raise CacheInvalidError("its joint angles or end-effector positions are not finite")


def verified_load(path: Path, spec: dict) -> tuple[RenderSet, bool]:
    """Load ``path`` and check it against ``spec``: (renders, upgraded) where ``upgraded`` says the file was
    of an older version (no key and digest) and passed the shape checks. Raises :class:`CacheInvalidError`."""
    try:
        renders, key, digest = _read(path)
    except Exception as err:  # noqa: BLE001 - any read failure (BadZipFile, EOFError, zlib, ...) means "damaged"
        raise CacheInvalidError(f"it cannot be read ({type(err).__name__}: {err})") from err
    expected = cache_key(spec)
    if key is not None and key != expected:
        raise CacheInvalidError(f"it was written for another spec (key {key}, expected {expected})")
    check_renders(renders, spec)
    if digest is not None and digest != renders.digest():
        raise CacheInvalidError("its content does not match the digest stored in it")
    return renders, key is None or digest is None


STALE_TMP_S = 60.0  # a temporary file not modified for this long belongs to a killed writer


def clean_stale_tmp(cache_dir: Path, max_age_s: float = STALE_TMP_S) -> list[Path]:
    """Remove temporary files of interrupted cache writes (``.renders-*.tmp`` idle for ``max_age_s``)."""
    removed = []
    now = time.time()
    for tmp in Path(cache_dir).glob(".renders-*.tmp"):
        try:
            if now - tmp.stat().st_mtime > max_age_s:
                tmp.unlink()
                removed.append(tmp)
        except OSError:
            pass  # another process removed or renamed it first
    return removed


def cache_key(spec: dict) -> str:
    """A short stable hash of a JSON-serialisable description of the renders."""
    blob = json.dumps({"version": CACHE_VERSION, **spec}, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def cache_path(cache_dir: str | Path, spec: dict) -> Path:
    """The cache file of the renders ``spec`` describes."""
    return Path(cache_dir) / f"renders-{cache_key(spec)}.npz"


NPZ_OVERHEAD = 2048  # bytes of a cache file besides its arrays: zip entries, headers, key and digest


def estimated_render_bytes(n: int, resolution: int, n_joints: int, body: bool = False) -> int:
    """Bytes of the cache file of ``n`` renders at ``resolution`` (RGB, two bit-packed masks, a third with
    ``body``, joint angles and end-effector positions), as :meth:`RenderSet.to_bytes` writes it."""
    packed = resolution * math.ceil(resolution / 8)
    per_frame = 3 * resolution * resolution + (3 if body else 2) * packed + 4 * n_joints + 12
    return n * per_frame + NPZ_OVERHEAD


def in_memory_bytes(n: int, resolution: int, n_joints: int, body: bool = False) -> int:
    """Bytes ``n`` renders take in memory (masks unpacked, one byte a pixel)."""
    return n * ((6 if body else 5) * resolution * resolution + 4 * n_joints + 12)


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (``MemAvailable`` of /proc/meminfo); None where unknown."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def human_bytes(n: float) -> str:
    """``1536`` -> ``1.5 KB`` (powers of 1024)."""
    for unit in ("bytes", "KB", "MB", "GB"):
        if n < 1024 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TB"


class CapacityError(ValueError):
    """A render that cannot fit the disk of its cache, or the memory (the message names the keys to change)."""


def check_capacity(cache_dir: str | Path | None, counts: Mapping[str, int], cached: set[str], resolution: int,
                   n_joints: int, body: bool = False) -> None:
    """Refuse, before anything is rendered, renders of ``counts`` (split -> frames; the splits in ``cached``
    are read from the cache, not rendered) that would not fit: the new cache files on the free space of
    ``cache_dir``'s disk, or every split's frames (and the largest file being written) in the memory available.

    Raises:
        CapacityError: one line with the estimate, what is free, and the keys to lower.
    """
    todo = {s: n for s, n in counts.items() if s not in cached}
    if not todo:
        return
    n = sum(todo.values())
    what = f"rendering {n} frames at {resolution}x{resolution} ({', '.join(todo)})"
    lower = f"lower {', '.join(f'data.n_{s}' for s in todo)} or data.resolution"
    if cache_dir is not None:
        need = sum(estimated_render_bytes(k, resolution, n_joints, body) for k in todo.values())
        probe = Path(cache_dir)
        while not probe.exists() and probe != probe.parent:
            probe = probe.parent
        free = shutil.disk_usage(probe).free
        if need > free:
            raise CapacityError(f"{what} needs about {human_bytes(need)} in the render cache {cache_dir}; "
                                f"{human_bytes(free)} are free there: {lower}, or put the cache on a larger disk "
                                "(paths.cache_dir=DIR or SELFMODEL_CACHE=DIR)")
    memory = available_memory()
    if memory is not None:
        held = in_memory_bytes(sum(counts.values()), resolution, n_joints, body)
        need = held + max(estimated_render_bytes(k, resolution, n_joints, body) for k in todo.values())
        if need > memory:
            raise CapacityError(f"{what} needs about {human_bytes(need)} of memory; {human_bytes(memory)} are "
                                f"available: {lower}")


def load_or_build(cache_dir: str | Path | None, spec: dict, build) -> tuple[RenderSet, bool]:
    """Load the renders described by ``spec`` from the cache, or ``build()`` and store them.

    Returns:
        (renders, built): ``built`` is False when the cache was reused.
    """
    if cache_dir is None:
        return build(), True
    key = cache_key(spec)
    path = cache_path(cache_dir, spec)
    if Path(cache_dir).is_dir():
        clean_stale_tmp(Path(cache_dir))
    if path.exists():
        try:
            renders, upgraded = verified_load(path, spec)
        except CacheInvalidError as err:
            # A damaged cache is not the user's data: render it again (once) rather than fail or use it.
            print(f"warning: render cache {path} is invalid: {err}; rendering it again", file=sys.stderr)
        else:
            if upgraded:  # an older file without key and digest: store them, no need to render again
                _store(path, renders, spec, key)
            return renders, False
    renders = build()
    check_renders(renders, spec)
    _store(path, renders, spec, key)
    return renders, True


def _store(path: Path, renders: RenderSet, spec: dict, key: str) -> None:
    atomic_write_bytes(path, renders.to_bytes(key))
    atomic_write_text(path.with_suffix(".json"), json.dumps(spec, indent=2, sort_keys=True, default=str))
