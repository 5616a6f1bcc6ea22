"""Record random poses of the arm: ``python -m hardware.record --out DIR --frames N [--sim] [key=value ...]``.

For each frame index i the recorder draws pose i from ``(seed, i)`` alone (uniform within the configured
limits, rejecting poses the simulator says self-collide or hit the ground), commands it, waits until the arm
settles, grabs a camera frame and appends frame + measured angles to the recording. Because pose i depends
only on (seed, i), a recording that was killed resumes with exactly the poses it would have had: run the same
command again. Settings come from ``conf/hardware/xl330.yaml`` (``--config``), overridden by ``key=value``
arguments such as ``arm.port=/dev/ttyUSB1 camera.source=1 record.seed=3``.
"""

from __future__ import annotations

import argparse
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hardware.bus import ServoBus
from hardware.recording import RecordingWriter

DEFAULT_CONFIG = Path(__file__).resolve().parents[1] / "conf" / "hardware" / "xl330.yaml"


def pose_for_index(
    seed: int, index: int, limits: np.ndarray, is_valid: Callable[[np.ndarray], bool] | None = None,
    max_tries: int = 10_000,
) -> np.ndarray:
    """Pose ``index`` of the sequence of ``seed``: (n,) float64 radians, uniform in ``limits`` (n, 2)."""
    rng = np.random.default_rng([seed, index])
    for _ in range(max_tries):
        q = rng.uniform(limits[:, 0], limits[:, 1])
        if is_valid is None or is_valid(q):
            return q
    raise RuntimeError(f"no valid pose found in {max_tries} draws for index {index}; check arm.limits")


@dataclass
class RecordSummary:
    start: int  # frames already in the recording before this session
    recorded: int  # frames added by this session
    total: int
    elapsed_s: float
    unsettled: int  # frames taken after a settle timeout (their measured angles are still exact)
    max_error: float  # largest |measured - goal| of this session, rad
    mean_error: float

    @property
    def fps(self) -> float:
        return self.recorded / self.elapsed_s if self.elapsed_s > 0 else 0.0


def record(
    bus: ServoBus,
    camera,
    writer: RecordingWriter,
    n_frames: int,
    seed: int,
    is_valid: Callable[[np.ndarray], bool] | None = None,
    settle_delay: float = 0.0,
    min_frame_interval: float = 0.0,
    progress: bool = True,
    on_frame: Callable[[int], None] | None = None,
) -> RecordSummary:
    """Record frames ``len(writer) .. n_frames - 1``; torque is off when this returns or raises.

    ``settle_delay`` (s, on the bus's clock) lets vibrations die down after settling; ``min_frame_interval``
    (s, wall clock) paces the recording, e.g. to keep the servos cool.
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    start = len(writer)
    errors: list[float] = []
    unsettled = 0
    t0 = time.monotonic()
    columns = (TextColumn("[bold]recording"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[fps]:.1f} frames/s"), TimeRemainingColumn())
    completed = False
    try:
        bus.enable_torque()
        with Progress(*columns, disable=not progress, console=Console(stderr=True)) as bar:
            task = bar.add_task("record", total=n_frames, completed=start, fps=0.0)
            for i in range(start, n_frames):
                tick = time.monotonic()
                goal = pose_for_index(seed, i, bus.limits, is_valid)
                bus.write_goals(goal)
                try:
                    q = bus.wait_until_settled()
                except TimeoutError:
                    unsettled += 1
                    q = bus.read_positions()
                if settle_delay > 0:
                    bus._sleep(settle_delay)
                    q = bus.read_positions()
                frame = camera.read()
                writer.append(q, goal, frame, time.time())
                errors.append(float(np.abs(q - goal).max()))
                if on_frame is not None:
                    on_frame(i)
                elapsed = time.monotonic() - t0
                bar.update(task, completed=i + 1, fps=(i + 1 - start) / max(elapsed, 1e-9))
                wait = min_frame_interval - (time.monotonic() - tick)
                if wait > 0:
                    time.sleep(wait)
        bus.write_goals(np.asarray(bus.config.rest))
        try:
            bus.wait_until_settled()
        except TimeoutError:
            warnings.warn("arm did not reach the rest pose before torque off", stacklevel=2)
        completed = True
    finally:
        try:
            bus.disable_torque()
        except Exception:
            if completed:
                raise  # otherwise the recording's own error is the one to see
    return RecordSummary(
        start=start, recorded=len(writer) - start, total=len(writer), elapsed_s=time.monotonic() - t0,
        unsettled=unsettled, max_error=max(errors, default=0.0),
        mean_error=float(np.mean(errors)) if errors else 0.0,
    )


def load_config(path: str | Path, overrides: list[str]):
    from omegaconf import OmegaConf

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"hardware config {path} does not exist")
    cfg = OmegaConf.load(path)
    bad = [o for o in overrides if "=" not in o]
    if bad:
        raise ValueError(f"override {bad[0]!r} is not key=value (e.g. arm.port=/dev/ttyUSB1)")
    cfg = OmegaConf.merge(cfg, OmegaConf.from_dotlist(overrides))
    return OmegaConf.to_container(cfg, resolve=True)


def main(argv: list[str] | None = None) -> RecordSummary:
    parser = argparse.ArgumentParser(prog="python -m hardware.record", description=__doc__.split("\n")[0])
    parser.add_argument("--out", required=True, help="recording folder (created, or resumed if it exists)")
    parser.add_argument("--frames", type=int, required=True, help="total frames the recording should hold")
    parser.add_argument("--sim", action="store_true", help="record the simulated arm instead of the real one")
    parser.add_argument("--config", default=str(DEFAULT_CONFIG), help="hardware YAML (default: %(default)s)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("overrides", nargs="*", help="config overrides key=value, e.g. arm.port=/dev/ttyUSB1")
    args = parser.parse_args(argv)
    if args.frames < 1:
        parser.error(f"--frames must be >= 1, got {args.frames}")

    from hardware.config import ArmConfig

    cfg = load_config(args.config, args.overrides)
    arm_cfg = ArmConfig.from_dict(cfg["arm"])
    rec = cfg["record"]
    resolution = int(rec["resolution"])
    if args.sim:
        from hardware.camera import SimCamera
        from hardware.sim_arm import SimArmBus

        bus: ServoBus = SimArmBus(arm_cfg, resolution=resolution, **cfg.get("sim", {}))
        camera = SimCamera(bus)
        source = "sim"
    else:
        from hardware.bus import DynamixelBus
        from hardware.camera import OpenCVCamera

        camera = OpenCVCamera(resolution=resolution, **cfg["camera"])
        bus = DynamixelBus(arm_cfg)
        source = "dynamixel"
    is_valid = None
    if rec.get("validity", "sim") == "sim":
        if args.sim:
            is_valid = bus.is_valid  # type: ignore[attr-defined]
        else:
            from sim.arm import ArmSimulator

            is_valid = ArmSimulator(resolution=16).is_valid
    elif rec.get("validity") != "none":
        raise ValueError(f"record.validity = {rec.get('validity')!r}; allowed: sim, none")

    manifest = {
        "joint_names": list(arm_cfg.joint_names),
        "resolution": resolution,
        "seed": int(rec["seed"]),
        "source": source,
        "arm": arm_cfg.to_dict(),
        "camera": camera.info(),
        "white_wall": bool(rec.get("white_wall", True)),
    }
    with bus, camera, RecordingWriter(args.out, manifest) as writer:
        summary = record(
            bus, camera, writer, args.frames, int(rec["seed"]), is_valid=is_valid,
            settle_delay=float(rec.get("settle_delay", 0.0)),
            min_frame_interval=float(rec.get("min_frame_interval", 0.0)), progress=not args.no_progress,
        )
    print(
        f"{args.out}: {summary.total} frames ({summary.recorded} new, resumed at {summary.start}), "
        f"{summary.elapsed_s:.1f} s, {summary.fps:.1f} frames/s, settle timeouts {summary.unsettled}, "
        f"|measured - goal| max {summary.max_error:.4f} rad, mean {summary.mean_error:.4f} rad"
    )
    return summary


if __name__ == "__main__":
    main()
