"""Benchmark: scene frames per second (``background=scene``, every effect on, 640 x 480 -> 100 x 100).

    .venv/bin/python bench/scene_render.py                 # 200 frames, 1 and 2 rendering processes
    .venv/bin/python bench/scene_render.py --frames 400 --workers 2

It renders the training split of ``data=sim background=scene`` without the cache, as the datamodule does
(spawned workers, each with its own OpenGL context), and prints the time to make the texture bank (once per
run), frames/s (worker start-up included), the projected time of an 8,000-frame training set (bank included),
and the machine's load average before and after each run: on a shared machine the numbers are only as good
as the load beside them. It also prints the CPU time of each stage of one in-process frame (CPU time is less
sensitive to the load beside it than wall time).
"""

from __future__ import annotations

import argparse
import os
import time

from rich.console import Console
from rich.table import Table

import sim  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from selfmodel.data.scenes import SceneBackground, _SceneWorker, procedural_textures
from selfmodel.data.sim import SimDataModule
from sim.arm import ArmSimulator


def _load() -> str:
    return "{:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def run(frames: int, workers: int, resolution: int) -> tuple[float, float, str, str]:
    """Seconds to make the texture bank, seconds to render ``frames`` (worker start-up included), load
    average before and after."""
    bg = SceneBackground(families="mixed", workers=workers)
    dm = SimDataModule(resolution=resolution, n_train=frames, n_val=1, n_test=1, cache_dir=None, background=bg,
                       progress=False)
    q = dm.poses("train")
    before = _load()
    procedural_textures.cache_clear()
    t = time.perf_counter()
    bg.bank()
    bank = time.perf_counter() - t
    t = time.perf_counter()
    bg.render_split(dm.simulator, q, "train", 0, progress=False)
    return bank, time.perf_counter() - t, before, _load()


def stages(resolution: int, n: int = 40) -> tuple[dict[str, float], float]:
    """CPU milliseconds per frame of each stage in this process (after a warm-up frame), and the wall ms of
    a whole frame."""
    bg = SceneBackground(families="mixed", workers=1)
    arm = ArmSimulator(resolution=resolution)
    worker = _SceneWorker(bg, arm)
    q = arm.sample_valid_poses(n + 1, 0)
    worker.frame(0, q, "train", 0)
    worker.timings = {}
    cpu, t = time.process_time(), time.perf_counter()
    for i in range(1, n + 1):
        worker.frame(i, q, "train", 0)
    wall = (time.perf_counter() - t) / n * 1000
    out = {k: v / n * 1000 for k, v in sorted(worker.timings.items(), key=lambda kv: -kv[1])}
    out["whole frame"] = (time.process_time() - cpu) / n * 1000
    worker.close()
    return out, wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    parser.add_argument("--resolution", type=int, default=100)
    args = parser.parse_args()
    console = Console(width=160)
    table = Table(title=f"scene frames, 640x480 -> {args.resolution}x{args.resolution}, every effect on "
                        f"({os.cpu_count()} CPUs)")
    for col in ("workers", "frames", "texture bank (s)", "rendering (s)", "frames/s", "8,000 frames (min)",
                "load before", "load after"):
        table.add_column(col, justify="right")
    for w in args.workers:
        bank, seconds, before, after = run(args.frames, w, args.resolution)
        fps = args.frames / seconds
        table.add_row(str(w), str(args.frames), f"{bank:.1f}", f"{seconds:.1f}", f"{fps:.1f}",
                      f"{(8000 / fps + bank) / 60:.1f}", before, after)
    console.print(table)
    before = _load()
    per_stage, wall = stages(args.resolution)
    st = Table(title=f"one process, CPU ms per frame by stage (mixed families; load {before} -> {_load()}; "
                     f"wall {wall:.1f} ms per frame)")
    st.add_column("stage")
    st.add_column("CPU ms", justify="right")
    for k, v in per_stage.items():
        st.add_row(k, f"{v:.1f}")
    console.print(st)


if __name__ == "__main__":
    main()
