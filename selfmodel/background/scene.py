"""``background=scene``: the arm rendered inside lit, cluttered 3-D scenes and seen through a camera model.

Unlike the other backgrounds, which are pasted behind a white-wall render, a scene changes the render itself
(shadows on the wall, objects in front of the arm, the arm's own shading), so :class:`SceneBackground`
renders whole frames: per pose it draws a scene family, a :class:`sim.scene.SceneSpec` and the camera's
:class:`selfmodel.corrupt.sensor.SensorParams` from the sample's seed, renders the centred square of the sensor
(640 x 480 by default) with :class:`sim.scene.SceneRenderer`, applies the sensor effects, and area-downsamples
to the data's resolution. The mask is the arm's visible moving parts from MuJoCo's segmentation pass.

:class:`selfmodel.data.sim.SimDataModule` calls :meth:`SceneBackground.render_split` instead of its white-wall
renderer when the background ``renders_scenes``; the frames are cached on disk like every render (the cache
key holds every setting of this object), and the ``noise=`` corruptions still apply on top, per epoch.
Rendering runs in ``workers`` processes (forked from a fork server, :func:`worker_context`; each with its own
OpenGL context).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from selfmodel.background.clutter import FAMILIES as TEXTURE_FAMILIES
from selfmodel.background.composited import SAMPLE_PHOTOS, ImageFolderBackground, sample_photo
from selfmodel.background.recording import RecordingDrift, recording_ids
from selfmodel.background.scene_families import SCENE_FAMILIES, check_families
from selfmodel.background.scene_worker import (
    SceneWorker,
    entry_point_hidden,
    init_worker,
    render_chunk,
    standard_start_method,
    worker_context,
)
from selfmodel.base.checks import dataclass_settings
from selfmodel.corrupt.sensor import SensorRanges
from selfmodel.data.cache import RenderSet
from selfmodel.data.seeding import sample_seed
from sim.scene import SceneRanges, sample_camera

SCENE_STREAM = 7
CAMERA_STREAM = 8  # the one camera of camera_jitter='fixed'
RECORDING_STREAM = 9  # a recording's scene (background.recording_frames)
CAMERA_JITTER = ("per_frame", "fixed", "none")
TEXTURE_SOURCES = ("procedural", "photos", "dir")
_MIX = 0x9E3779B97F4A7C15


@functools.lru_cache(maxsize=4)
def procedural_textures(per_family: int, size: int, seed: int) -> dict[str, list[np.ndarray]]:
    """``per_family`` (size, size, 3) uint8 textures of every procedural clutter family, from ``seed``
    (kept for the process). Made on one torch thread: the tensors are small, and with a thread per core on a
    busy machine 48 textures of 256 px took 23 s of wall time instead of 3 (and one thread gives the same
    bytes on every machine)."""
    out: dict[str, list[np.ndarray]] = {}
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for k, (name, fn) in enumerate(sorted(TEXTURE_FAMILIES.items())):
            imgs = []
            for j in range(per_family):
                g = torch.Generator().manual_seed((seed * 1000 + k * 100 + j) % 2**62)
                img = fn(g, size, size).clamp(0, 1)
                imgs.append((img.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8))
            out[name] = imgs
    finally:
        torch.set_num_threads(threads)
    return out


@dataclass(frozen=True)
class _Family:
    name: str
    scene: SceneRanges
    sensor: SensorRanges
    textures: tuple[int, ...]  # indices into the bank
    coverage: tuple[float, float] | None


class SceneBackground:
    """The arm in 3-D scenes (``background=scene``; every key documented in ``conf/background/scene.yaml``).

    Args:
        families: ``mixed`` (every family, ``random`` included), ``hard`` (the eight hard ones), one name or
            a list (``selfmodel.background.scene_families``).
        width, height: the sensor in pixels (640 x 480); its centred square is rendered.
        textures: ``procedural`` (the clutter generators, the default for training), ``photos`` (scikit-image's
            photographs, the held-out photo grid's: for test sets only) or ``dir`` (every photo in ``dir``).
        dir: the photo folder for ``textures: dir``.
        texture_size: side of each wall's texture; textures_per_family: procedural textures per family.
        shadow_size: shadow-map side in pixels.
        scene: overrides of :class:`sim.scene.SceneRanges` (the documented ranges).
        sensor: overrides of :class:`selfmodel.corrupt.sensor.SensorRanges`.
        seed_offset: mixed into every frame's seed (another value: other scenes for the same poses).
        texture_seed: seeds the procedural textures (None: 1 + seed_offset, so other scenes get other walls).
        coverage_tries: redraws of an ``occluded`` scene until its front objects cover the wanted share.
        workers: rendering processes (1: in this process).
        composite_share: share of the frames (drawn per frame) that are instead the white-wall render
            pasted onto ``composite`` (a background object, e.g. procedural clutter): training on a mix of
            scenes and composites. Those frames are made once, like the scenes; ``noise=`` still applies.
        composite: the background of the composited frames (required when ``composite_share > 0``).
        composite_fresh: the composited frames get a fresh ``composite`` background per sample and epoch, as
            ``background=clutter`` gives (the dataset pastes it behind the cached white-wall arm, see
            :meth:`composite_frames`), instead of the one made once with the render. Not in the cache key: the
            cached frames are the same either way.
        camera_jitter: ``per_frame`` (every frame its own camera jitter: many cameras, what a segmenter trains
            on), ``fixed`` (one jittered camera, drawn from the seed, for every frame of every split: a bench's
            camera a few mm off the pose it was calibrated at, for the whole recording) or ``none`` (the
            configured camera in every frame: a calibrated bench, what a self-model renders with);
            :meth:`recording_camera`. ``fixed`` takes no composite share: composited frames are white-wall
            renders from the configured camera.
        recording_frames: 0: every frame its own scene; N >= 1: the frames of a split come in recordings of N
            consecutive frames, each one scene, one camera and one arm look while the arm moves
            (:mod:`selfmodel.background.recording`); no composite share.
        recording_drift: how a recording's exposure and white balance drift over it
            (:class:`~selfmodel.background.recording.RecordingDrift`: ``exposure_ev``, ``white_balance``).
        shared_scene: recording k of every split is in the same scene (the training split's): a long recording
            whose held-out frames are the validation and test splits (the self-model of one recording).
    """

    name = "scene"
    renders_scenes = True

    def __init__(
        self,
        families: str | list[str] = "mixed",
        width: int = 640,
        height: int = 480,
        textures: str = "procedural",
        dir: str | None = None,
        texture_size: int = 256,
        textures_per_family: int = 8,
        shadow_size: int = 512,
        scene: dict | None = None,
        sensor: dict | None = None,
        seed_offset: int = 0,
        texture_seed: int | None = None,
        coverage_tries: int = 8,
        workers: int = 2,
        composite_share: float = 0.0,
        composite=None,
        composite_fresh: bool = False,
        camera_jitter: str = "per_frame",
        recording_frames: int = 0,
        recording_drift: dict | None = None,
        shared_scene: bool = False,
    ) -> None:
        self.families = check_families(list(families) if not isinstance(families, str) else families)
        if isinstance(width, bool) or int(width) != width or isinstance(height, bool) or int(height) != height:
            raise ValueError(f"background.width/height must be integers, got {width!r} x {height!r}")
        if not 8 <= int(height) <= int(width) <= 4096:
            raise ValueError(f"background.width x height = {width} x {height}: need 8 <= height <= width <= 4096")
        if textures not in TEXTURE_SOURCES:
            raise ValueError(f"background.textures = {textures!r}; allowed: {', '.join(TEXTURE_SOURCES)}")
        if textures == "dir" and (dir is None or str(dir) in ("", "???")):
            raise ValueError("background.textures=dir needs background.dir=PATH (a folder of PNG/JPEG photos)")
        if textures == "dir" and not Path(str(dir)).expanduser().is_dir():
            raise FileNotFoundError(f"background.dir {dir} is not a folder")
        for key, value, lo in (("texture_size", texture_size, 4), ("textures_per_family", textures_per_family, 1),
                               ("shadow_size", shadow_size, 0), ("coverage_tries", coverage_tries, 1),
                               ("workers", workers, 1)):
            if isinstance(value, bool) or int(value) != value or int(value) < lo:
                raise ValueError(f"background.{key} must be an integer >= {lo}, got {value!r}")
        self.width, self.height = int(width), int(height)
        self.textures, self.dir = textures, None if dir is None else str(dir)
        self.texture_size, self.textures_per_family = int(texture_size), int(textures_per_family)
        self.shadow_size = int(shadow_size)
        self.scene_overrides, self.sensor_overrides = dict(scene or {}), dict(sensor or {})
        self.seed_offset, self.coverage_tries, self.workers = int(seed_offset), int(coverage_tries), int(workers)
        self.texture_seed = 1 + self.seed_offset if texture_seed is None else int(texture_seed)
        if not 0.0 <= float(composite_share) <= 1.0:
            raise ValueError(f"background.composite_share must be in [0, 1], got {composite_share!r}")
        if composite_share > 0 and not hasattr(composite, "sample"):
            raise ValueError("background.composite_share > 0 needs background.composite: a background config "
                             "(e.g. _target_: selfmodel.background.composited.ProceduralBackground)")
        if getattr(composite, "renders_scenes", False):
            raise ValueError("background.composite must be a pasted background (clutter, images), not a scene")
        self.composite_share = float(composite_share)
        self.composite = composite if composite_share > 0 else None
        self.composite_fresh = bool(composite_fresh) and self.composite is not None
        if camera_jitter not in CAMERA_JITTER:
            raise ValueError(f"background.camera_jitter = {camera_jitter!r}; allowed: {', '.join(CAMERA_JITTER)}")
        if camera_jitter == "fixed" and self.composite is not None:
            raise ValueError("background.camera_jitter=fixed cannot go with background.composite_share > 0: the "
                             "composited frames are rendered from the configured camera (use none or per_frame)")
        self.camera_jitter = camera_jitter
        if isinstance(recording_frames, bool) or int(recording_frames) != recording_frames or recording_frames < 0:
            raise ValueError(f"background.recording_frames must be an integer >= 0, got {recording_frames!r}")
        if recording_frames and self.composite is not None:
            raise ValueError("background.recording_frames > 0 cannot go with background.composite_share > 0: a "
                             "recording is one scene")
        self.recording_frames = int(recording_frames)
        if not isinstance(shared_scene, bool):
            raise ValueError(f"background.shared_scene must be true or false, got {shared_scene!r}")
        self.shared_scene = shared_scene
        self.drift = RecordingDrift(**dataclass_settings(RecordingDrift, recording_drift, "background.recording_drift",
                                                         "a recording drift setting"))
        # Validate every family's ranges now: a bad key fails before anything renders.
        self._presets = {f: self._preset(f, None) for f in self.families}
        self._bank: list[np.ndarray] | None = None
        self._bank_groups: dict[str, tuple[int, ...]] = {}

    # -- configuration ------------------------------------------------------------------------------------
    def _preset(self, family: str, groups: dict[str, tuple[int, ...]] | None) -> _Family:
        preset = SCENE_FAMILIES[family]
        scene = SceneRanges.from_config({**self.scene_overrides, **preset["scene"]})
        # A switched-off part stays off in every family (the user's override wins over the family's):
        # a (0, 0) count, or no arm colours (the robot file's own materials).
        off = {key: (0, 0) for key in ("backdrops", "clutter_behind", "clutter_front", "lights")
               if key in self.scene_overrides and tuple(self.scene_overrides[key]) == (0, 0)}
        if "arm_colours" in self.scene_overrides and not tuple(self.scene_overrides["arm_colours"]):
            off["arm_colours"] = ()
        if off:
            scene = replace(scene, **off).checked()
        sensor_cfg = {**self.sensor_overrides, **preset["sensor"]}
        if "enabled" in self.sensor_overrides:
            sensor_cfg["enabled"] = self.sensor_overrides["enabled"]
        sensor = SensorRanges.from_config(sensor_cfg)
        textures: tuple[int, ...] = ()
        if groups is not None:
            want = preset.get("textures")
            textures = groups.get(want, ()) if self.textures == "procedural" and want else ()
            textures = textures or groups["all"]
        coverage = preset.get("coverage")
        if coverage is not None and scene.clutter_front[1] == 0:
            coverage = None
        return _Family(family, scene, sensor, textures, None if coverage is None else tuple(coverage))

    def cache_spec(self) -> dict:
        """Everything that changes a frame (the render cache's key holds it)."""
        digest = hashlib.sha256()
        here = Path(__file__).parent
        code = [*sorted((here.parent.parent / "sim" / "scene").glob("*.py")),
                *sorted((here.parent / "corrupt" / "sensor").glob("*.py")), Path(__file__), here / "scene_families.py"]
        for path in code:
            digest.update(path.read_bytes())
        photos = None
        if self.textures == "dir":
            photos = [f"{p.name}:{p.stat().st_size}" for p in ImageFolderBackground(self.dir).files]
        return {
            "families": self.families, "width": self.width, "height": self.height, "textures": self.textures,
            "photos": photos, "texture_size": self.texture_size, "textures_per_family": self.textures_per_family,
            "shadow_size": self.shadow_size, "scene": self.scene_overrides, "sensor": self.sensor_overrides,
            "seed_offset": self.seed_offset, "texture_seed": self.texture_seed, "coverage_tries": self.coverage_tries,
            "composite_share": self.composite_share,
            "camera_jitter": self.camera_jitter,
            "recording_frames": self.recording_frames,
            "shared_scene": self.shared_scene,
            "recording_drift": [self.drift.exposure_ev, self.drift.white_balance] if self.recording_frames else None,
            "composite": None if self.composite is None else {
                "type": type(self.composite).__name__,
                **{k: v for k, v in vars(self.composite).items() if isinstance(v, (int, float, str, list, tuple))},
            },
            "code": digest.hexdigest()[:16],
        }

    def sample(self, generator: torch.Generator, height: int, width: int) -> torch.Tensor:
        raise ValueError(
            "background=scene renders the arm inside 3-D scenes: it works with data=sim (not as a composited "
            "background of recorded frames or of an evaluation grid)"
        )

    # -- textures ---------------------------------------------------------------------------------------------
    def bank(self) -> tuple[list[np.ndarray], dict[str, tuple[int, ...]]]:
        """The texture bank (list of (h, w, 3) uint8) and which indices belong to each texture family."""
        if self._bank is None:
            if self.textures == "procedural":
                groups = procedural_textures(self.textures_per_family, self.texture_size, self.texture_seed)
                bank: list[np.ndarray] = []
                idx: dict[str, tuple[int, ...]] = {}
                for name, imgs in groups.items():
                    idx[name] = tuple(range(len(bank), len(bank) + len(imgs)))
                    bank += imgs
            elif self.textures == "photos":
                bank = [sample_photo(n).permute(1, 2, 0).numpy() for n in SAMPLE_PHOTOS]
                idx = {}
            else:
                bank = [img.permute(1, 2, 0).numpy() for img in ImageFolderBackground(self.dir).images]
                idx = {}
            idx["all"] = tuple(range(len(bank)))
            self._bank, self._bank_groups = bank, idx
        return self._bank, self._bank_groups

    # -- rendering --------------------------------------------------------------------------------------------
    def frame_rng(self, seed: int, split: str, index: int) -> np.random.Generator:
        base = sample_seed(seed, split, index, stream=SCENE_STREAM)
        return np.random.default_rng((base + self.seed_offset * _MIX) % 2**63)

    def recording_rng(self, seed: int, split: str, recording: int) -> np.random.Generator:
        """The generator of recording ``recording`` of ``split`` (its scene, camera settings and events)."""
        base = sample_seed(seed, "train" if self.shared_scene else split, recording, stream=RECORDING_STREAM)
        return np.random.default_rng((base + self.seed_offset * _MIX) % 2**63)

    def recording_camera(self, seed: int) -> tuple[np.ndarray, np.ndarray, float] | None:
        """The camera jitter (shift, rotation vector, field-of-view change) every frame shares, or None where
        each frame draws its own (``per_frame``). ``none``: zero, the configured camera. ``fixed``: one draw of
        :func:`sim.scene.sample_camera` with the configured ranges from the seed alone, so every split, and
        another ``seed_offset`` (other scenes in the same room), sees the camera the training frames saw."""
        if self.camera_jitter == "per_frame":
            return None
        if self.camera_jitter == "none":
            return np.zeros(3), np.zeros(3), 0.0
        rng = np.random.default_rng(sample_seed(seed, "train", 0, stream=CAMERA_STREAM))
        return sample_camera(rng, SceneRanges.from_config(self.scene_overrides))

    def family_of(self, seed: int, split: str, index: int) -> str:
        """The family frame ``index`` of ``split`` is drawn from (its first draws, no rendering):
        ``composite`` for a composited frame."""
        if self.recording_frames:
            rng = self.recording_rng(seed, split, index // self.recording_frames)
            return self.families[int(rng.integers(len(self.families)))]
        rng = self.frame_rng(seed, split, index)
        family = self.families[int(rng.integers(len(self.families)))]
        return "composite" if self.composite is not None and rng.uniform() < self.composite_share else family

    def composite_frames(self, seed: int, split: str, n: int) -> np.ndarray:
        """(n,) bool: which frames of ``split`` are composited (white-wall arm on ``composite``), from their
        seeds alone (no rendering); all False without a composite share."""
        if self.composite is None:
            return np.zeros(n, dtype=bool)
        return np.array([self.family_of(seed, split, i) == "composite" for i in range(n)], dtype=bool)

    def render_split(self, simulator, q: np.ndarray, split: str, seed: int, progress: bool = True) -> RenderSet:
        """Render every pose of ``q`` (N, DOF) in its scene; the :class:`RenderSet` the datamodule caches."""
        n = len(q)
        resolution = simulator.resolution
        if resolution > self.height:
            raise ValueError(
                f"data.resolution {resolution} is larger than background.height {self.height}: the frames are "
                "downsampled from the render, never enlarged"
            )
        self.bank()  # made once here and sent to the workers with this object
        chunks = [c for c in np.array_split(np.arange(n), max(1, min(n, self.workers * 4))) if len(c)]
        results: dict[int, tuple] = {}
        bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                       TimeRemainingColumn(), disable=not progress, transient=True)
        with bar:
            task = bar.add_task(f"rendering {split} scenes", total=n)
            if self.workers == 1 or n < 2 * self.workers:
                threads = torch.get_num_threads()  # the worker renders on one thread; the caller's count stays
                worker = SceneWorker(self, simulator)
                try:
                    for c in chunks:
                        results[int(c[0])] = worker.render(c, q, split, seed)
                        bar.advance(task, len(c))
                finally:
                    worker.close()
                    torch.set_num_threads(threads)
            else:
                with ProcessPoolExecutor(self.workers, mp_context=worker_context(),
                                         initializer=init_worker, initargs=(self, simulator)) as pool:
                    # The workers are launched as the chunks are submitted. A composite background whose class
                    # lives in the entry point needs it run again in every worker.
                    hide = type(self.composite).__module__ != "__main__"
                    with standard_start_method(), entry_point_hidden() if hide else contextlib.nullcontext():
                        futures = {int(c[0]): pool.submit(render_chunk, c, q, split, seed) for c in chunks}
                    for start, fut in futures.items():
                        results[start] = fut.result()
                        bar.advance(task, len(results[start][0]))
        parts = [results[k] for k in sorted(results)]
        rgb, robot, geom, body = (np.concatenate([p[j] for p in parts]) for j in range(4))
        ee = np.stack([simulator.end_effector(qi) for qi in q]).astype(np.float32)
        recording = recording_ids(n, self.recording_frames) if self.recording_frames else None
        return RenderSet(q=q.astype(np.float32), rgb=rgb, robot_mask=robot, geometry_mask=geom, ee=ee,
                         body_mask=body, recording=recording)


def occlusion(robot: np.ndarray, robot_alone: np.ndarray) -> float:
    """Share of the robot's pixels a scene covers: 1 - visible / unoccluded (0 when the robot is out of view)."""
    total = int(robot_alone.sum())
    return 0.0 if total == 0 else 1.0 - int((robot & robot_alone).sum()) / total


__all__ = ["SCENE_STREAM", "SceneBackground", "occlusion", "procedural_textures"]
