"""The processes that render scene frames: one :class:`SceneWorker` per process (its renderer, texture bank and
family presets), started from a fork server that has imported the renderer's modules once.

:meth:`selfmodel.background.scene.SceneBackground.render_split` hands chunks of frame indices to the workers;
every frame comes from its own seed (a recording's scene from its recording's seed), so the frames are the same
whichever worker renders them and in whatever order.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_all_start_methods, get_context, get_start_method, set_start_method
from multiprocessing.context import BaseContext

import cv2
import numpy as np
import torch

from selfmodel.background.recording import plan_recording, recording_index
from selfmodel.corrupt.sensor import apply_sensor, area_downsample, sample_sensor
from sim.robot import robot_xml
from sim.scene import SceneRenderer, pixel_flow, sample_scene, spread_flow


class SceneWorker:
    """The renderer, texture bank and family presets of one process."""

    def __init__(self, background, simulator) -> None:
        torch.set_num_threads(1)
        cv2.setNumThreads(1)
        self.bg, self.sim = background, simulator
        bank, groups = background.bank()
        self.presets = {f: background._preset(f, groups) for f in background.families}
        self.resolution = simulator.resolution
        self.reach = float(simulator.workspace[1])
        self.timings: dict[str, float] | None = None  # CPU seconds per stage, when set to a dict
        self._cameras: dict[int, tuple | None] = {}  # the recording's camera per seed (background.recording_camera)
        self._plans: dict[tuple, tuple] = {}  # the recording being rendered: its family and plan
        self.renderer = SceneRenderer(
            robot_xml(simulator.robot), simulator.camera, background.width, background.height, bank,
            background.texture_size, background.shadow_size, mask_size=simulator.resolution,
        )

    def _tick(self, stage: str, since: float) -> float:
        """Add the CPU time since ``since`` to ``stage`` (when :attr:`timings` is on) and restart the clock."""
        now = time.process_time()
        if self.timings is not None:
            self.timings[stage] = self.timings.get(stage, 0.0) + now - since
        return now

    def _draw_scene(self, fam, q: np.ndarray, rng: np.random.Generator, camera) -> tuple:
        """A scene of family ``fam`` around the arm at pose ``q``: (spec, the arm's whole silhouette at the
        scene's camera or None); an occluded family's scene is redrawn until its front objects cover the wanted
        share of the arm."""
        r, bg = self.renderer, self.bg
        points = self.sim.surface_points(q, 128, rng)
        frame = r.scene_frame(points, self.reach)
        body = None
        qd = q.astype(np.float64)
        for _ in range(bg.coverage_tries if fam.coverage else 1):
            spec = sample_scene(rng, fam.scene, frame, len(fam.textures), len(r.moving_parts))
            if camera is not None:
                spec.camera_shift, spec.camera_rotvec, spec.fov_delta_deg = camera
            for b in [*spec.backdrops, *([spec.table] if spec.table is not None else [])]:
                b.texture = fam.textures[b.texture]
            if fam.coverage is None:
                break
            # Redraws need the segmentation pass only; the accepted scene is lit once, by the caller.
            visible = int(r.visible_robot(qd, spec).sum())
            body = r.robot_only_mask()
            covered = 1.0 - visible / max(int(body.sum()), 1)
            if fam.coverage[0] <= covered <= fam.coverage[1]:
                break
        return spec, body

    def _recording(self, r_index: int, q_all: np.ndarray, split: str, seed: int) -> tuple:
        """(family, :class:`RecordingPlan`) of recording ``r_index`` of ``split``, drawn once from the recording's
        own seed (the same in whichever worker renders its frames)."""
        key = (split, seed, r_index)
        if key not in self._plans:
            bg = self.bg
            n = bg.recording_frames
            rng = bg.recording_rng(seed, split, r_index)
            fam = self.presets[bg.families[int(rng.integers(len(bg.families)))]]
            first = r_index * n
            spec, _ = self._draw_scene(fam, q_all[first], rng, self._camera(seed))
            length = min(n, len(q_all) - first)
            plan = plan_recording(rng, spec, sample_sensor(rng, fam.sensor), length, bg.drift,
                                  distractor=fam.name == "distractor", light_change=fam.name == "light_change")
            self._plans = {key: (fam, plan)}  # a worker renders its chunk's recordings in turn
        return self._plans[key]

    def _camera(self, seed: int):
        if seed not in self._cameras:
            self._cameras[seed] = self.bg.recording_camera(seed)
        return self._cameras[seed]

    def frame(
        self, i: int, q_all: np.ndarray, split: str, seed: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Frame ``i`` of ``split``: its RGB (res, res, 3) uint8, the arm's visible moving parts, the robot and
        base (what a composited background must not cover) and the arm's whole silhouette (occluders ignored),
        each (res, res) bool."""
        bg, r = self.bg, self.renderer
        t = time.process_time()
        rng = bg.frame_rng(seed, split, i)
        q = q_all[i].astype(np.float64)
        if bg.recording_frames:
            r_index, k = recording_index(i, bg.recording_frames)
            fam, plan = self._recording(r_index, q_all, split, seed)
            spec, body = plan.spec_at(k), None
            params = plan.sensor_at(k, sample_sensor(rng, fam.sensor))
            q_prev = q_all[i - 1] if k > 0 else q_all[i]
            t = self._tick("scene draw", t)
        else:
            fam = self.presets[bg.families[int(rng.integers(len(bg.families)))]]
            if bg.composite is not None and rng.uniform() < bg.composite_share:
                out = self._composited(q_all[i], rng)
                self._tick("composited frame", t)
                return out
            spec, body = self._draw_scene(fam, q_all[i], rng, self._camera(seed))
            t = self._tick("scene draw", t)
            params = None
            q_prev = q_all[i - 1]
        out = r.render(q, spec)
        t = self._tick("render (dress, lit + ids)", t)
        if body is None:  # what the self-model is scored against: the body, whatever covers it
            body = r.robot_only_mask()
        t = self._tick("body mask", t)
        if params is None:
            params = sample_sensor(rng, fam.sensor)
        flow = None
        if params.motion > 0:
            # The exposure spans the move towards the previous pose, centred on this pose.
            q2 = q + 0.5 * params.motion * (q_prev.astype(np.float64) - q)
            half = pixel_flow(r.model, r.data, out.geom_id, out.depth, r.is_movable, r.camera_pose(), q, q2)
            s = r.side
            scale = s / out.geom_id.shape[0]
            flow = cv2.resize(2.0 * half, (s, s), interpolation=cv2.INTER_NEAREST) * scale
            robot_big = cv2.resize(out.robot.astype(np.uint8), (s, s), interpolation=cv2.INTER_NEAREST) > 0
            flow = spread_flow(flow, robot_big)
            t = self._tick("motion flow", t)
        noise_gen = torch.Generator().manual_seed(int(rng.integers(2**62)))
        rgb = apply_sensor(out.rgb, params, flow, (bg.width, bg.height), noise_gen)
        t = self._tick("sensor effects", t)
        rgb = area_downsample(rgb[None], self.resolution)[0]
        geometry = (out.geom_id >= 0) & ~r.scene_geoms[np.maximum(out.geom_id, 0)]
        self._tick("downsample", t)
        return rgb, out.robot, geometry, body

    def _composited(
        self, q: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The white-wall render of ``q`` pasted onto the composite background."""
        out = self.sim.render(q)
        g = torch.Generator().manual_seed(int(rng.integers(2**62)))
        h, w = out.rgb.shape[:2]
        back = self.bg.composite.sample(g, h, w).float().clamp(0, 1)
        back = (back.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        rgb = np.where(out.geometry_mask[..., None], out.rgb, back)
        return rgb, out.robot_mask, out.geometry_mask, out.robot_mask

    def render(self, idx: np.ndarray, q_all: np.ndarray, split: str, seed: int) -> tuple[np.ndarray, ...]:
        """The frames ``idx`` of ``split`` stacked: RGB, visible masks, geometry masks, body masks."""
        frames = [self.frame(int(i), q_all, split, seed) for i in idx]
        return tuple(np.stack([f[j] for f in frames]) for j in range(4))

    def close(self) -> None:
        self.renderer.close()


_WORKER: SceneWorker | None = None
# What the rendering workers need, imported once by the fork server they are forked from.
_PRELOAD = ["sim", "selfmodel.background.scene_worker"]


@contextlib.contextmanager
def entry_point_hidden():
    """While workers are launched, hide the caller's entry point from multiprocessing, which otherwise makes
    every worker run it again (``train.py``: torch, Lightning, Hydra; seconds a worker, for every split). The
    workers need nothing from it: their tasks and everything they unpickle live in importable modules."""
    main = sys.modules.get("__main__")
    saved = {k: main.__dict__[k] for k in ("__file__", "__spec__") if main is not None and k in main.__dict__}
    try:
        main.__dict__.pop("__file__", None)
        if "__spec__" in saved:
            main.__spec__ = None  # multiprocessing reads it, and runs a module given by name again
        yield
    finally:
        if main is not None:
            main.__dict__.update(saved)


@contextlib.contextmanager
def standard_start_method():
    """While workers are launched, a start method every new Python process knows. A process whose global
    method is a library's own (joblib's ``loky`` in a Hydra joblib sweep job) would hand that name to the
    fork server, which cannot find it and dies (BrokenPipeError in the job); the platform's default is
    used for the launch and the caller's restored after it."""
    method = get_start_method(allow_none=True)
    foreign = method is not None and method not in get_all_start_methods()
    if foreign:
        set_start_method(None, force=True)
    try:
        yield
    finally:
        if foreign:
            set_start_method(method, force=True)


def worker_context() -> BaseContext:
    """How rendering workers start: forked from a fork server that has imported the renderer's modules once
    (``spawn`` re-imports torch, MuJoCo and the caller's entry point in every worker, 4 s and more each, and
    again for every split); ``spawn`` where there is no fork server. Either way a worker opens its own OpenGL
    context after it starts, and its frames are the same (each frame comes from its own seed)."""
    if "forkserver" not in get_all_start_methods():
        return get_context("spawn")
    ctx = get_context("forkserver")
    ctx.set_forkserver_preload(_PRELOAD)
    return ctx


def init_worker(background, simulator) -> None:
    global _WORKER
    os.environ.setdefault("MUJOCO_GL", "egl")
    _WORKER = SceneWorker(background, simulator)


def start_workers(background, simulator, workers: int) -> float:
    """Seconds until ``workers`` rendering processes are ready (started as :meth:`SceneBackground.render_split`
    starts them, each with its renderer built), measured by holding each one in a barrier until all have
    started; ``bench/scene_render.py`` reports it apart from the frames."""
    ctx = worker_context()
    t = time.perf_counter()
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_probe,
                             initargs=(background, simulator, ctx.Barrier(workers))) as pool:
        with standard_start_method(), entry_point_hidden():
            futures = [pool.submit(_probe, k) for k in range(workers)]
        pids = {f.result() for f in futures}
    if len(pids) != workers:
        raise RuntimeError(f"{workers} rendering workers expected, {len(pids)} answered")
    return time.perf_counter() - t


_BARRIER = None


def _init_probe(background, simulator, barrier) -> None:
    global _BARRIER
    _BARRIER = barrier
    init_worker(background, simulator)


def _probe(_: int) -> int:
    _BARRIER.wait(timeout=600)  # every worker holds one task: each has started
    return os.getpid()


def render_chunk(idx: np.ndarray, q_all: np.ndarray, split: str, seed: int):
    if _WORKER is None:
        raise RuntimeError("scene worker used before its initializer ran")
    return _WORKER.render(idx, q_all, split, seed)
