"""Record random poses of the arm: ``python -m hardware.record out=DIR frames=N [--sim] [key=value ...]``.

For each frame index i the recorder draws pose i from ``(seed, i)`` alone (uniform within the configured
limits, rejecting poses the simulator says self-collide or hit the ground, or cannot be reached from the rest
pose on a straight collision-free path), moves there within ``arm.max_velocity`` / ``arm.max_acceleration``
(straight if that path is free, else through the rest pose), waits until the arm settles, grabs a camera
frame and appends frame + measured angles to the recording. Because pose i depends only on (seed, i), a
recording that was killed resumes with exactly the poses it would have had: run the same command again.

Any number of servos: one entry per servo in ``arm.ids`` and the other per-servo keys of the arm, with the arm's
URDF/MJCF as ``robot=PATH`` for the collision check and ``--sim`` (its moving joints are the servos, in order);
``record.base_in_mask`` goes into the manifest, so that ``data=recorded`` knows whether the masks hold the base.

The angles stored with a frame are measured, never a single read taken on trust: two reads in a row within
``arm.settle_tol`` of the goal (:meth:`~hardware.servo.ServoBus.wait_until_settled`), again after
``record.settle_delay``. A servo fault, a bus failure (a dead servo, corrupt replies, a lost port) or a joint
that stops following its goal stops the recording at once with one line naming the servo, its joint, what to
do and whether torque-off reached every servo; a frame whose joints did not settle is never recorded unless
``record.allow_unsettled=true``. Every frame recorded before stays as it is. Settings:
``conf/hardware/record.yaml`` (+ ``xl330.yaml``), Hydra overrides such as ``arm.port=/dev/ttyUSB1
camera.source=1 record.seed=3``.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from hardware.bus import DynamixelBus
from hardware.camera import open_camera
from hardware.cli import StoppedError, as_dict, run_command
from hardware.config import ArmConfig
from hardware.faults import BusError, TorqueOffError, describe
from hardware.motion import move_duration, path_is_valid, plan
from hardware.recording import RecordingWriter
from hardware.servo import ServoBus, SettleTimeoutError
from hardware.sim_arm import SimArmBus
from sim.arm import ArmSimulator
from sim.robot import RobotOptions, robot_spec

DEFAULT_CONFIG = Path(__file__).resolve().parents[1] / "conf" / "hardware" / "xl330.yaml"
# How pose i is drawn (stored in the manifest; resuming needs the same rule)
POSE_RULE = "uniform-in-limits, valid, straight free path from rest/2"
# per frame besides the move, on the real arm (s): servo lag and settling, camera flush and read, disk
FRAME_OVERHEAD_S = 0.3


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
    raise ValueError(f"no valid pose found in {max_tries} draws for index {index}; check arm.limits and arm.rest")


def reachable_from_rest(
    rest: np.ndarray, is_valid: Callable[[np.ndarray], bool] | None
) -> Callable[[np.ndarray], bool] | None:
    """The pose test of the recorder: valid, and reachable from ``rest`` along a collision-free straight line
    (so that the route through the rest pose is always there)."""
    if is_valid is None:
        return None
    rest = np.asarray(rest, dtype=np.float64)
    return lambda q: bool(is_valid(q)) and path_is_valid(rest, q, is_valid)


def estimate_seconds(
    config: ArmConfig, seed: int, n_frames: int, is_valid: Callable[[np.ndarray], bool] | None,
    per_frame_s: float, sample: int = 200,
) -> tuple[float, float]:
    """(motion seconds per frame, estimated total seconds) of recording ``n_frames`` frames.

    Motion: the mean duration of the planned, profile-limited moves between the first ``sample`` poses of the
    sequence (through the rest pose where the recorder would take that route). ``per_frame_s``: everything
    else per frame (the servos' lag behind the profile and settling, ``record.settle_delay``, camera flush and
    read, writing the frame).
    """
    rest = np.asarray(config.rest, dtype=np.float64)
    pose_ok = reachable_from_rest(rest, is_valid)
    limits = config.limits_array
    prev, total = rest, 0.0
    k = max(1, min(sample, n_frames))
    for i in range(k):
        goal = pose_for_index(seed, i, limits, pose_ok)
        for w in plan(prev, goal, is_valid, via=rest):
            total += move_duration(w - prev, config.velocity_limits, config.acceleration_limits)
            prev = w
    motion = total / k
    return motion, n_frames * (motion + per_frame_s)


def settled_angles(bus: ServoBus, settle_delay: float, allow_unsettled: bool) -> tuple[np.ndarray, bool]:
    """(angles to record (n,) rad, whether the joints settled) once a move has ended.

    Settled: two reads in a row within ``arm.settle_tol`` of the goal, and again after ``settle_delay`` s (on
    the bus's clock). Not settled within ``arm.settle_timeout``: :class:`SettleTimeoutError`, or with
    ``allow_unsettled`` two agreeing reads within ``arm.following_error`` of the goal.
    """
    try:
        q = bus.wait_until_settled()
        if settle_delay > 0:
            bus._sleep(settle_delay)
            q = bus.wait_until_settled()
        return q, True
    except SettleTimeoutError:
        if not allow_unsettled:
            raise
        return bus.measure(bus.goal, confirm=True), False


def torque_off(bus: ServoBus) -> TorqueOffError | None:
    """Torque off on every servo; the servos it did not reach, or None."""
    try:
        bus.disable_torque()
    except TorqueOffError as off:
        return off
    return None


@dataclass
class RecordSummary:
    start: int  # frames already in the recording when this run started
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
    allow_unsettled: bool = False,
) -> RecordSummary:
    """Record frames ``len(writer) .. n_frames - 1``; torque is off when this returns or raises.

    ``settle_delay`` (s, on the bus's clock) lets vibrations die down after settling; ``min_frame_interval``
    (s, wall clock) paces the recording, e.g. to keep the servos cool. Any failure of the bus (a servo fault,
    a silent or dead servo, a lost port, a joint that does not follow) or, unless ``allow_unsettled``, a
    settle timeout raises :class:`~hardware.cli.StoppedError` naming the frame and what torque-off did
    (``torque_reported``); nothing is written for that frame and every earlier one is kept. Any other
    exception is raised as it is once torque is off (as a StoppedError when torque-off missed a servo).
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    start = len(writer)
    errors: list[float] = []
    unsettled = 0
    rest = np.asarray(bus.config.rest, dtype=np.float64)
    pose_ok = reachable_from_rest(rest, is_valid)
    t0 = time.monotonic()
    columns = (TextColumn("[bold]recording"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[fps]:.1f} frames/s"), TimeRemainingColumn())
    i = start
    try:
        bus.enable_torque()
        with Progress(*columns, disable=not progress, console=Console(stderr=True)) as bar:
            task = bar.add_task("record", total=n_frames, completed=start, fps=0.0)
            for i in range(start, n_frames):
                tick = time.monotonic()
                goal = pose_for_index(seed, i, bus.limits, pose_ok)
                bus.move_to(goal, is_valid, via=rest)
                q, settled = settled_angles(bus, settle_delay, allow_unsettled)
                unsettled += not settled
                frame = camera.read()
                writer.append(q, goal, frame, max(time.time(), writer.last_timestamp + 1e-6))
                errors.append(float(np.abs(q - goal).max()))
                if on_frame is not None:
                    on_frame(i)
                elapsed = time.monotonic() - t0
                bar.update(task, completed=i + 1, fps=(i + 1 - start) / max(elapsed, 1e-9))
                wait = min_frame_interval - (time.monotonic() - tick)
                if wait > 0:
                    time.sleep(wait)
        bus.move_to(rest, is_valid, via=rest)
        try:
            bus.wait_until_settled()
        except SettleTimeoutError:
            warnings.warn("arm did not reach the rest pose before torque off", stacklevel=2)
    except BaseException as err:
        off = torque_off(bus)
        hardware = isinstance(err, (BusError, SettleTimeoutError))
        if off is None and not hardware:
            raise  # not the arm's doing (the camera, Ctrl-C, a bug), and torque is off
        hint = "" if not isinstance(err, SettleTimeoutError) else (
            "; check for an obstruction, or set record.allow_unsettled=true to record such frames anyway"
        )
        kept = f"{len(writer)} frames kept" + (", torque off" if off is None else "")
        stopped = StoppedError(
            f"recording {writer.path} stopped at frame {i} ({kept}): {describe(err)}{hint}"
            + ("" if off is None else f"; {off}")
        )
        stopped.torque_reported = True
        raise stopped from err
    bus.disable_torque()  # a recording that ran through: a servo torque-off does not reach is an error
    return RecordSummary(
        start=start, recorded=len(writer) - start, total=len(writer), elapsed_s=time.monotonic() - t0,
        unsettled=unsettled, max_error=max(errors, default=0.0),
        mean_error=float(np.mean(errors)) if errors else 0.0,
    )


def load_config(path: str | Path, overrides: list[str]) -> dict[str, Any]:
    """A hardware YAML merged with ``key=value`` overrides, as plain containers (for scripts and tests)."""
    from omegaconf import OmegaConf

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"hardware config {path} does not exist")
    cfg = OmegaConf.merge(OmegaConf.load(path), OmegaConf.from_dotlist(overrides))
    return OmegaConf.to_container(cfg, resolve=True)


def robot_options(cfg: DictConfig, arm: ArmConfig, sim: bool) -> RobotOptions:
    """The simulated arm behind ``--sim`` and ``record.validity=sim``: ``robot`` (a URDF/MJCF file whose moving
    joints, in order, are the servos of ``arm.ids``, limited to ``arm.limits``) or the project's 4-DOF arm; its
    base drawn dark (in the colour mask) when ``record.base_in_mask``."""
    robot = cfg.get("robot")
    variant = str(cfg.sim.get("variant", "intact")) if sim else "intact"
    base = base_in_mask(cfg)
    if robot is None or not str(robot).strip():
        return RobotOptions(variant=variant, mask_base=base)
    return RobotOptions(path=str(robot), variant=variant, joint_limits=arm.limits, mask_base=base)


def base_in_mask(cfg: DictConfig) -> bool:
    """``record.base_in_mask``, a boolean (ValueError naming the key otherwise)."""
    value = cfg.record.get("base_in_mask", False)
    if not isinstance(value, bool):
        raise ValueError(f"record.base_in_mask = {value!r}; allowed: true, false")
    return value


def check_robot_joints(options: RobotOptions, arm: ArmConfig) -> None:
    """ValueError (one line) unless the robot has one moving joint per servo of ``arm.ids``."""
    if options.is_default_arm:
        names = list(ArmSimulator(resolution=8).joint_names)
        which = "the project's arm (robot=null)"
    else:
        model = robot_spec(RobotOptions(path=options.path)).compile()
        names = [model.joint(j).name or f"joint{j}" for j in range(model.njnt)]
        which = f"robot={options.path}"
    if len(names) != arm.n_joints:
        raise ValueError(
            f"{which} has {len(names)} moving joints {names} but arm.ids has {arm.n_joints} servos "
            f"{list(arm.ids)}; set robot=PATH to your arm's URDF/MJCF (moving joints in arm.ids order), or "
            "record.validity=none to skip the collision check (not with --sim)"
        )


def arm_simulator(options: RobotOptions, arm: ArmConfig, resolution: int) -> ArmSimulator:
    """The simulator of ``options`` for an arm of ``arm.ids`` servos; its errors name the hardware keys."""
    try:
        check_robot_joints(options, arm)
        return ArmSimulator(variant=options.variant, resolution=resolution, robot=options)
    except (ValueError, FileNotFoundError) as err:
        text = str(err).replace("data.robot", "robot").replace("data.joint_limits", "arm.limits")
        raise type(err)(text) from None


def open_arm(cfg: DictConfig, resolution: int, sim: bool):
    """(bus, camera, validity test) for ``source=sim`` or the real arm; nothing moves yet."""
    arm_cfg = ArmConfig.from_dict(as_dict(cfg.arm))
    validity = cfg.record.get("validity", "sim")
    if validity not in ("sim", "none"):
        raise ValueError(f"record.validity = {validity!r}; allowed: sim, none")
    options = robot_options(cfg, arm_cfg, sim)
    simulator = None
    if sim or validity == "sim":  # built before the bus opens: a wrong robot file touches no servo
        simulator = arm_simulator(options, arm_cfg, resolution if sim else 16)
    if sim:
        sim_cfg = {k: v for k, v in as_dict(cfg.sim).items() if k != "variant"}
        bus: ServoBus = SimArmBus(arm_cfg, resolution=resolution, variant=options.variant, robot=options,
                                  simulator=simulator, **sim_cfg)
    else:
        bus = DynamixelBus(arm_cfg)
    try:
        camera = open_camera(as_dict(cfg.camera), resolution, bus if sim else None)
    except BaseException:
        bus.close()
        raise
    is_valid = None
    if validity == "sim" and simulator is not None:
        is_valid = bus.is_valid if sim else simulator.is_valid  # type: ignore[attr-defined]
    return bus, camera, is_valid


def check_source(source: str) -> bool:
    """True for ``source=sim``; ValueError unless ``sim`` or ``dynamixel``."""
    if source not in ("sim", "dynamixel"):
        raise ValueError(f"source = {source!r}; allowed: dynamixel, sim (--sim is short for source=sim)")
    return source == "sim"


def run(cfg: DictConfig) -> RecordSummary:
    """The command: record ``cfg.frames`` frames into ``cfg.out``."""
    out = str(cfg.out)  # a missing mandatory value fails here, before the arm is touched
    frames = int(cfg.frames)
    if frames < 1:
        raise ValueError(f"frames = {frames}; must be >= 1")
    sim = check_source(cfg.source)
    rec = cfg.record
    resolution = int(rec.resolution)
    bus, camera, is_valid = open_arm(cfg, resolution, sim)
    manifest = {
        "joint_names": list(bus.config.joint_names),
        "resolution": resolution,
        "seed": int(rec.seed),
        "poses": POSE_RULE if is_valid is not None else "uniform-in-limits/2",
        "source": "sim" if sim else "dynamixel",
        "arm": bus.config.to_dict(),
        "camera": camera.info(),
        "white_wall": bool(rec.get("white_wall", True)),
        "base_in_mask": base_in_mask(cfg),
        "robot": None if cfg.get("robot") is None else str(cfg.robot),
    }
    with bus, camera, RecordingWriter(out, manifest) as writer:
        if not sim and len(writer) < frames:
            motion, total = estimate_seconds(bus.config, int(rec.seed), frames - len(writer), is_valid,
                                             FRAME_OVERHEAD_S + float(rec.settle_delay))
            speed = bus.config.to_dict()["max_velocity"]
            print(f"{out}: {frames - len(writer)} frames to record, about {total / 3600:.1f} h "
                  f"({motion:.2f} s of motion per frame at arm.max_velocity={speed} rad/s)")
        summary = record(
            bus, camera, writer, frames, int(rec.seed), is_valid=is_valid,
            settle_delay=float(rec.settle_delay), min_frame_interval=float(rec.min_frame_interval),
            progress=bool(cfg.progress), allow_unsettled=bool(rec.allow_unsettled),
        )
    print(
        f"{out}: {summary.total} frames ({summary.recorded} new, resumed at {summary.start}), "
        f"{summary.elapsed_s:.1f} s, {summary.fps:.1f} frames/s, settle timeouts {summary.unsettled}, "
        f"|measured - goal| max {summary.max_error:.4f} rad, mean {summary.mean_error:.4f} rad"
    )
    return summary


def main(argv: list[str] | None = None) -> RecordSummary | None:
    return run_command("record", run, __doc__, argv)


if __name__ == "__main__":
    main()
