"""Benchmark: scene frames per second (``background=scene``, every effect on, 640 x 480 -> 100 x 100).

    .venv/bin/python bench/scene_render.py                 # 200 frames, 1 and 2 rendering processes
    .venv/bin/python bench/scene_render.py --frames 400 --workers 2
    .venv/bin/python bench/scene_render.py --baseline DIR  # also: this code against DIR's, taking turns
    .venv/bin/python bench/scene_render.py --recording-frames 60   # recordings of 60 frames (one scene each)

``--baseline DIR`` (another checkout of the project, e.g. ``git worktree add /tmp/base main``) renders the
same frames in one process with DIR's code and with this code, in turns (``--rounds`` each), so both see the
same machine; it prints the frames/s and CPU ms per frame of each turn and the ratio of the medians.

It renders the training split of ``data=sim background=scene`` without the cache, as the datamodule does
(worker processes, each with its own OpenGL context), and prints the time to make the texture bank (once per
run), the workers' start-up (timed apart by starting the same pool: the first time, with the fork server the
workers are forked from, and again), frames/s with start-up and without it (steady), the time of an
8,000-frame training set extrapolated from them (bank + first start-up + 8,000 frames at the steady rate),
and the machine's load average before and after each run: on a shared machine the numbers are only as good
as the load beside them. It also prints the CPU time of each stage of one in-process frame (CPU time is less
sensitive to the load beside it than wall time).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's code, not an installed copy

import sim  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from selfmodel.background.scene import SceneBackground, procedural_textures
from selfmodel.background.scene_worker import SceneWorker, start_workers
from selfmodel.data.sim import SimDataModule
from sim.arm import ArmSimulator


def _load() -> str:
    return "{:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def startup(bg: SceneBackground, simulator, workers: int) -> tuple[float, float]:
    """Seconds until ``workers`` rendering processes are ready, started as ``render_split`` starts them: the
    first time (the fork server starts too, once per process) and again (forked from the running server, as
    the frames' own pool is); (0, 0) for one worker (it renders in this process)."""
    if workers == 1:
        return 0.0, 0.0
    return start_workers(bg, simulator, workers), start_workers(bg, simulator, workers)


def run(frames: int, workers: int, resolution: int, recording: int = 0) -> tuple[float, float, float, float, str, str]:
    """Seconds to make the texture bank, to start the workers the first time and again (measured apart, as
    ``render_split`` starts them), to render ``frames`` (its own worker start-up included); load average
    before and after."""
    bg = SceneBackground(families="mixed", workers=workers, recording_frames=recording)
    dm = SimDataModule(resolution=resolution, n_train=frames, n_val=1, n_test=1, cache_dir=None, background=bg,
                       progress=False)
    q = dm.poses("train")
    before = _load()
    procedural_textures.cache_clear()
    t = time.perf_counter()
    bg.bank()
    bank = time.perf_counter() - t
    first, again = startup(bg, dm.simulator, workers)
    t = time.perf_counter()
    bg.render_split(dm.simulator, q, "train", 0, progress=False)
    return bank, first, again, time.perf_counter() - t, before, _load()


def stages(resolution: int, n: int = 40, recording: int = 0) -> tuple[dict[str, float], float]:
    """CPU milliseconds per frame of each stage in this process (after a warm-up frame), and the wall ms of
    a whole frame."""
    bg = SceneBackground(families="mixed", workers=1, recording_frames=recording)
    arm = ArmSimulator(resolution=resolution)
    worker = SceneWorker(bg, arm)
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


# One in-process frame loop, written against the API both this code and an older checkout have (the
# background, its worker, the simulator), so ``--baseline`` can time either.
_FRAME_LOOP = """
import json, sys, time
import sim
from selfmodel.background.scene import SceneBackground
from selfmodel.background.scene_worker import SceneWorker
from sim.arm import ArmSimulator
n, resolution, offset = (int(a) for a in sys.argv[1:4])
worker = SceneWorker(SceneBackground(families="mixed", workers=1), ArmSimulator(resolution=resolution))
q = ArmSimulator(resolution=resolution).sample_valid_poses(offset + n + 1, 0)
worker.frame(offset, q, "train", 0)
cpu, wall = time.process_time(), time.perf_counter()
for i in range(offset + 1, offset + n + 1):
    worker.frame(i, q, "train", 0)
cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
worker.close()
import selfmodel
print(json.dumps({"fps": n / wall, "cpu_ms": cpu / n * 1000, "code": selfmodel.__file__}))
"""


def frame_loop(code: Path, frames: int, resolution: int, offset: int) -> dict[str, float]:
    """frames/s (wall) and CPU ms per frame of ``frames`` in-process frames rendered by the checkout ``code``
    (poses ``offset + 1 ...``, after one warm-up frame), in a fresh process on one thread."""
    env = {**os.environ, "PYTHONPATH": str(code), "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", _FRAME_LOOP, str(frames), str(resolution), str(offset)],
                         cwd=code, env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"bench/scene_render.py: the frame loop failed in {code}:\n{out.stderr[-2000:]}")
    result = json.loads(out.stdout.strip().splitlines()[-1])
    if not Path(result["code"]).resolve().is_relative_to(code.resolve()):
        raise SystemExit(f"bench/scene_render.py: the frame loop in {code} imported {result['code']}")
    return result


def compare(baseline: Path, frames: int, resolution: int, rounds: int, console: Console) -> None:
    """This code against ``baseline``'s, in turns, the same frames each turn; prints a table."""
    here = Path(__file__).resolve().parent.parent
    table = Table(title=f"one process, {frames} frames a turn, in turns: {baseline} (before) and {here} (after)")
    for col in ("turn", "code", "frames/s", "CPU ms per frame", "load before", "load after"):
        table.add_column(col, justify="right")
    runs: dict[str, list[dict[str, float]]] = {"before": [], "after": []}
    for k in range(rounds):
        for name, code in (("before", baseline), ("after", here)) if k % 2 == 0 else (("after", here),
                                                                                      ("before", baseline)):
            before = _load()
            r = frame_loop(code, frames, resolution, offset=k * frames)
            runs[name].append(r)
            table.add_row(str(k + 1), name, f"{r['fps']:.1f}", f"{r['cpu_ms']:.1f}", before, _load())
    med = {name: {key: statistics.median(r[key] for r in rs) for key in ("fps", "cpu_ms")}
           for name, rs in runs.items()}
    table.add_row("median", "before", f"{med['before']['fps']:.1f}", f"{med['before']['cpu_ms']:.1f}", "", "")
    table.add_row("median", "after", f"{med['after']['fps']:.1f}", f"{med['after']['cpu_ms']:.1f}", "", "")
    table.add_row("ratio", "after / before", f"{med['after']['fps'] / med['before']['fps']:.2f}x",
                  f"{med['before']['cpu_ms'] / med['after']['cpu_ms']:.2f}x less", "", "")
    console.print(table)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    parser.add_argument("--resolution", type=int, default=100)
    parser.add_argument("--recording-frames", type=int, default=0,
                        help="frames per recording (background.recording_frames; 0: a scene per frame)")
    parser.add_argument("--baseline", type=Path, default=None, help="another checkout to time against")
    parser.add_argument("--rounds", type=int, default=4, help="turns of each code with --baseline")
    parser.add_argument("--ab-frames", type=int, default=60, help="frames a turn with --baseline")
    args = parser.parse_args()
    console = Console(width=160)
    if args.baseline is not None:
        if not (args.baseline / "selfmodel" / "data" / "scenes.py").is_file():
            raise SystemExit(f"bench/scene_render.py: --baseline {args.baseline} is not a checkout of this project")
        compare(args.baseline.resolve(), args.ab_frames, args.resolution, args.rounds, console)
    table = Table(title=f"scene frames, 640x480 -> {args.resolution}x{args.resolution}, every effect on "
                        f"({os.cpu_count()} CPUs); 8,000 frames = bank + first start-up + 8,000 / steady "
                        "frames/s (an extrapolation from this run)")
    for col in ("workers", "frames", "texture bank (s)", "start-up, first (s)", "start-up, again (s)",
                "rendering (s)", "frames/s (with start-up)", "steady frames/s", "8,000 frames (min)", "load before",
                "load after"):
        table.add_column(col, justify="right")
    for w in args.workers:
        bank, first, again, seconds, before, after = run(args.frames, w, args.resolution, args.recording_frames)
        steady = args.frames / max(seconds - again, 1e-9)  # the frames' pool starts from the running server
        table.add_row(str(w), str(args.frames), f"{bank:.1f}", f"{first:.1f}", f"{again:.1f}", f"{seconds:.1f}",
                      f"{args.frames / seconds:.1f}", f"{steady:.1f}", f"{(bank + first + 8000 / steady) / 60:.1f}",
                      before, after)
    console.print(table)
    before = _load()
    per_stage, wall = stages(args.resolution, recording=args.recording_frames)
    st = Table(title=f"one process, CPU ms per frame by stage (mixed families; load {before} -> {_load()}; "
                     f"wall {wall:.1f} ms per frame)")
    st.add_column("stage")
    st.add_column("CPU ms", justify="right")
    for k, v in per_stage.items():
        st.add_row(k, f"{v:.1f}")
    console.print(st)


if __name__ == "__main__":
    main()
