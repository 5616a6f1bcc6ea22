"""Servo bus: the small interface the recorder needs, and its Dynamixel XL330 implementation.

Safety rules every implementation follows: a goal outside the configured limits is refused before anything
is sent; a silent bus raises :class:`BusTimeoutError` after a bounded number of retries instead of hanging;
torque goes off when the bus is closed, when the ``with`` block ends by an exception, at interpreter exit, and
on SIGTERM/SIGHUP (which are turned into ``SystemExit`` so the ``with`` block unwinds; Ctrl-C already raises
``KeyboardInterrupt``). SIGKILL cannot be caught: the servos then hold their last goal with torque on.

``dynamixel_sdk`` is imported only when a :class:`DynamixelBus` is created.
"""

from __future__ import annotations

import atexit
import math
import os
import signal
import threading
import time
import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hardware import protocol as p
from hardware.config import ArmConfig, check_within_limits
from hardware.motion import interpolate, plan

# XL330-M288 control table, Protocol 2.0 (ROBOTIS e-manual)
ADDR_MODEL_NUMBER = 0  # 2 bytes, 1200 for XL330-M288
ADDR_DRIVE_MODE = 10  # 1 byte, EEPROM; bit 2: 0 = velocity-based profile, 1 = time-based profile
ADDR_OPERATING_MODE = 11  # 1 byte, 3 = position control (EEPROM: write with torque off)
ADDR_MAX_POSITION_LIMIT = 48  # 4 bytes, EEPROM, ticks
ADDR_MIN_POSITION_LIMIT = 52  # 4 bytes, EEPROM, ticks
ADDR_TORQUE_ENABLE = 64  # 1 byte
ADDR_HARDWARE_ERROR = 70  # 1 byte: HW_* bits of hardware.protocol
ADDR_PROFILE_ACCELERATION = 108  # 4 bytes; velocity-based: 214.577 rev/min^2 per unit, 0 = unlimited
ADDR_PROFILE_VELOCITY = 112  # 4 bytes; velocity-based: 0.229 rev/min per unit, 0 = unlimited
ADDR_GOAL_POSITION = 116  # 4 bytes
ADDR_MOVING = 122  # 1 byte
ADDR_PRESENT_POSITION = 132  # 4 bytes, signed
POSITION_CONTROL_MODE = 3
DRIVE_MODE_TIME_BASED = 0x04
FOLLOWING_ERROR = 0.3  # rad behind the goal sent 0.25 s earlier: reason to read the hardware error status
VELOCITY_UNIT = 0.229 * 2 * math.pi / 60  # rad/s per Profile Velocity unit
ACCELERATION_UNIT = 214.577 * 2 * math.pi / 3600  # rad/s^2 per Profile Acceleration unit

FAULT_ADVICE = {
    p.HW_OVERLOAD: "free the joint (a jam, a cable, a collision) and lower arm.max_acceleration or the load",
    p.HW_OVERHEATING: "let the servo cool down and pace the recording (record.min_frame_interval)",
    p.HW_INPUT_VOLTAGE: "check the 5 V supply and its cable (3.7-6 V at the servo)",
    p.HW_ELECTRICAL_SHOCK: "check the wiring and the supply for a short",
    p.HW_ENCODER: "check the servo (an encoder error that returns after a reboot means a broken servo)",
}


def profile_units(max_velocity: float, max_acceleration: float) -> tuple[int, int]:
    """(Profile Velocity, Profile Acceleration) register values, velocity-based profile, never above the
    limits (rounded down) and never 0 (which would mean unlimited)."""
    return (max(1, math.floor(max_velocity / VELOCITY_UNIT + 1e-9)),
            max(1, math.floor(max_acceleration / ACCELERATION_UNIT + 1e-9)))


LATENCY_SYSFS = Path("/sys/bus/usb-serial/devices")


def latency_timer_ms(port: str, sysfs: Path = LATENCY_SYSFS) -> int | None:
    """The FTDI latency timer (ms) of a USB serial port such as the U2D2's, or None where there is none.

    Linux's default is 16 ms: every reply then waits up to 16 ms in the adapter, so one sync read takes
    about 16 ms instead of about 1 ms at 1 Mbps. 1 ms is what ROBOTIS recommends.
    """
    try:
        return int((sysfs / Path(os.path.realpath(port)).name / "latency_timer").read_text().strip())
    except (OSError, ValueError):
        return None


class BusError(RuntimeError):
    """The bus answered, but wrongly (corrupt packets after every retry, or a servo reported an error)."""


class BusTimeoutError(BusError, TimeoutError):
    """No answer: the servo is unpowered, unplugged, or has another ID or baud rate."""


class ServoFaultError(BusError):
    """A servo shut itself down (Hardware Error Status != 0): which one, why, and what to do."""

    def __init__(self, dxl_id: int, joint: str, status: int) -> None:
        self.dxl_id, self.joint, self.status = dxl_id, joint, status
        advice = "; ".join(text for bit, text in FAULT_ADVICE.items() if status & bit) or "check the servo"
        super().__init__(
            f"servo ID {dxl_id} ({joint}) shut down: {p.describe_hardware_error(status)} (Hardware Error Status "
            f"0x{status:02x}, address 70); its torque is off. What to do: {advice}; then power-cycle the arm or "
            f"reboot the servo (python -m hardware.reboot ids=[{dxl_id}]) and run the same command again "
            "(a recording resumes where it stopped)"
        )


class SettleTimeoutError(TimeoutError):
    """The joints did not reach their goal within ``settle_timeout`` and no servo reports a fault."""


class ServoBus(ABC):
    """All joints of one arm. Angles are radians, shape (n_joints,), in the calibrated joint frame."""

    def __init__(self, config: ArmConfig) -> None:
        self.config = config
        self.limits = config.limits_array
        self._goal: np.ndarray | None = None

    @property
    def n_joints(self) -> int:
        return self.config.n_joints

    @property
    def goal(self) -> np.ndarray | None:
        """The last goal sent, (n,) radians, or None."""
        return None if self._goal is None else self._goal.copy()

    @abstractmethod
    def enable_torque(self) -> None: ...

    @abstractmethod
    def disable_torque(self) -> None: ...

    @abstractmethod
    def read_positions(self) -> np.ndarray:
        """Measured joint angles, (n,) float64 radians."""

    @abstractmethod
    def _send_goals(self, q: np.ndarray) -> None:
        """Send already-checked goals (n,) radians to all joints at once."""

    def check_faults(self) -> None:  # noqa: B027 - a bus without fault reporting has nothing to check
        """Raise :class:`ServoFaultError` if a servo reports a hardware error (nothing to check here)."""

    def write_goals(self, q: np.ndarray) -> None:
        """Command all joints at once; ValueError (and nothing sent) if any goal is outside the limits.

        This is one step: :meth:`move_to` is the way to go somewhere within the speed limits.
        """
        q = check_within_limits(q, self.limits, self.config.joint_names)
        self._send_goals(q)
        self._goal = q.copy()

    def move_to(
        self,
        q: np.ndarray,
        is_valid: Callable[[np.ndarray], bool] | None = None,
        via: np.ndarray | None = None,
        max_velocity: float | None = None,
    ) -> int:
        """Go to ``q`` (n,) rad along a collision-free path (:func:`hardware.motion.plan`), one interpolated
        goal every ``config.command_period`` s within ``arm.max_velocity`` / ``arm.max_acceleration``
        (``max_velocity`` may only lower the speed). Every waypoint is checked against the limits before the
        first one is sent; faults are polled about every 0.25 s. Returns the number of goals sent.
        """
        cfg = self.config
        q = check_within_limits(q, self.limits, cfg.joint_names)
        v = cfg.max_velocity if max_velocity is None else min(float(max_velocity), cfg.max_velocity)
        start = self._goal if self._goal is not None else self.read_positions()
        waypoints = plan(start, q, is_valid, via)
        goals, prev = [], start
        for w in waypoints:
            goals.append(interpolate(prev, w, v, cfg.max_acceleration, cfg.command_period))
            prev = w
        steps = np.concatenate(goals)
        for row in steps:
            check_within_limits(row, self.limits, cfg.joint_names)
        poll_every = max(1, round(0.25 / cfg.command_period))
        deadline = self._now()
        for k, row in enumerate(steps):
            self.write_goals(row)
            deadline += cfg.command_period
            if (k + 1) % poll_every == 0:
                # a shut-down servo reports itself here (alert bit: ServoFaultError); one that lags far
                # behind its goals is asked for its hardware error, in case the bus does not set the bit
                lag = np.abs(self.read_positions() - steps[max(0, k - poll_every)])
                if lag.max() > FOLLOWING_ERROR:
                    self.check_faults()
            wait = deadline - self._now()
            if wait > 0:
                self._sleep(wait)
        return len(steps)

    def _now(self) -> float:
        return time.monotonic()

    def _sleep(self, seconds: float) -> None:
        time.sleep(seconds)

    def wait_until_settled(self, tol: float | None = None, timeout: float | None = None) -> np.ndarray:
        """Poll until every joint is within ``tol`` rad of its goal; return the measured angles (n,).

        After ``timeout`` seconds (defaults from the config) the servos' hardware errors are read: a fault
        raises :class:`ServoFaultError`, otherwise :class:`SettleTimeoutError` names the joints still off.
        """
        if self._goal is None:
            raise ValueError("wait_until_settled called before any write_goals")
        tol = self.config.settle_tol if tol is None else tol
        timeout = self.config.settle_timeout if timeout is None else timeout
        deadline = self._now() + timeout
        while True:
            q = self.read_positions()
            err = np.abs(q - self._goal)
            if np.all(err <= tol):
                return q
            if self._now() >= deadline:
                self.check_faults()
                off = ", ".join(
                    f"joint {j} ({self.config.joint_names[j]}) off by {err[j]:.4f} rad"
                    for j in np.flatnonzero(err > tol)
                )
                raise SettleTimeoutError(f"arm did not settle within {timeout} s (tol {tol} rad): {off}")
            self._sleep(self.config.poll_interval)

    def close(self) -> None:
        """Turn torque off and release the bus."""
        self.disable_torque()

    def __enter__(self) -> ServoBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _import_sdk() -> Any:
    try:
        import dynamixel_sdk
    except ImportError as e:  # pragma: no cover - the SDK is a declared dependency
        raise ImportError("the real arm needs dynamixel-sdk: pip install dynamixel-sdk") from e
    return dynamixel_sdk


class DynamixelBus(ServoBus):
    """XL330-M288 servos on one U2D2 / USB serial port, Protocol 2.0, sync read and sync write.

    Opening checks every servo before anything moves: ping (and the model number when
    ``config.model_number`` is set), no pending hardware error, position-control mode (a servo in another
    mode is switched to it), a velocity-based profile (Drive Mode bit 2 cleared), and the configured
    ``arm.limits`` inside the servo's EEPROM Min/Max Position Limit (refused otherwise). Then Profile
    Velocity and Profile Acceleration are written from ``arm.max_velocity`` / ``arm.max_acceleration``.
    Torque stays off until :meth:`enable_torque`. ``check=False`` only pings (for ``hardware.calibrate``
    and ``hardware.reboot``, which move nothing and must reach a servo that is in a fault).

    A status packet with the alert bit (bit 7 of its error byte) makes the bus read that servo's Hardware
    Error Status (address 70) and raise :class:`ServoFaultError`; only torque-off accepts it silently.
    """

    def __init__(self, config: ArmConfig, check: bool = True) -> None:
        super().__init__(config)
        sdk = _import_sdk()
        self._sdk = sdk
        if config.port.startswith("/dev/") and not os.path.exists(config.port):
            raise FileNotFoundError(
                f"arm.port: serial port {config.port} does not exist (is the U2D2 plugged in?)"
            )
        latency = latency_timer_ms(config.port)
        if latency is not None and latency > 1:
            name = Path(os.path.realpath(config.port)).name
            warnings.warn(
                f"the latency timer of {name} is {latency} ms, so every servo read waits for it; set it to 1 ms: "
                f"echo 1 | sudo tee {LATENCY_SYSFS / name / 'latency_timer'} (docs/real_arm.md)",
                stacklevel=2,
            )
        self._port = sdk.PortHandler(config.port)
        self._ph = sdk.PacketHandler(2.0)
        try:
            opened = self._port.openPort() and self._port.setBaudRate(config.baudrate)
        except Exception as e:  # pyserial raises SerialException (an OSError) with its own text
            raise ConnectionError(f"arm.port: cannot open serial port {config.port}: {e}") from e
        if not opened:
            raise ConnectionError(f"arm.port: cannot open serial port {config.port} at {config.baudrate} baud")
        self._open = True
        self._torque_on = False
        self._prev_handlers: dict[int, Any] = {}
        self._names = dict(zip(config.ids, config.joint_names, strict=True))
        atexit.register(self._emergency_off)
        self._install_signal_handlers()
        try:
            self._writer = sdk.GroupSyncWrite(self._port, self._ph, ADDR_GOAL_POSITION, 4)
            self._check_servos(full=check)
        except BaseException:
            self._release()
            raise

    # -- low level -----------------------------------------------------------------------------------------

    def _call(
        self, what: str, fn: Callable[[], tuple[Any, int, int]], dxl_id: int | None = None,
        alert: str = "fault",
    ) -> Any:
        """One SDK transaction with bounded retries; its value, or BusError / BusTimeoutError.

        ``alert``: what a reply with the alert bit means: ``"fault"`` (read address 70 of ``dxl_id`` and raise
        :class:`ServoFaultError`) or ``"ignore"`` (the reply is still a success: torque-off, reading 70).
        """
        sdk = self._sdk
        results = []
        for attempt in range(self.config.retries + 1):
            if attempt:
                time.sleep(0.002)  # let the rest of a broken reply arrive, then drop it
                self._port.clearPort()
            self._port.is_using = False  # left set by the SDK when a transfer was interrupted
            value, result, error = fn()
            if result == sdk.COMM_SUCCESS:
                if error & p.ERRBIT_ALERT:  # the hardware error explains whatever else the reply says
                    if alert == "ignore":
                        return value
                    if dxl_id is not None:
                        self._raise_fault(dxl_id)
                if error & ~p.ERRBIT_ALERT:
                    text = self._ph.getRxPacketError(error & ~p.ERRBIT_ALERT)
                    raise BusError(f"{what}: servo reported {text} (error {error})")
                return value
            results.append(result)
        attempts = len(results)
        if all(r == sdk.COMM_RX_TIMEOUT for r in results):
            raise BusTimeoutError(
                f"{what}: no reply on {self.config.port} after {attempts} attempts; check power, wiring, "
                f"IDs {list(self.config.ids)} and baud rate {self.config.baudrate}"
            )
        raise BusError(f"{what}: failed after {attempts} attempts: {self._ph.getTxRxResult(results[-1])}")

    def _write(self, dxl_id: int, address: int, size: int, value: int, what: str, alert: str = "fault") -> None:
        fn = {1: self._ph.write1ByteTxRx, 2: self._ph.write2ByteTxRx, 4: self._ph.write4ByteTxRx}[size]
        self._call(what, lambda: (None, *fn(self._port, dxl_id, address, value)), dxl_id, alert)

    def _read(self, dxl_id: int, address: int, size: int, what: str, alert: str = "fault") -> int:
        fn = {1: self._ph.read1ByteTxRx, 2: self._ph.read2ByteTxRx, 4: self._ph.read4ByteTxRx}[size]
        return self._call(what, lambda: fn(self._port, dxl_id, address), dxl_id, alert)

    def _write1(self, dxl_id: int, address: int, value: int, what: str) -> None:
        self._write(dxl_id, address, 1, value, what)

    def _read1(self, dxl_id: int, address: int, what: str) -> int:
        return self._read(dxl_id, address, 1, what)

    def hardware_error(self, dxl_id: int) -> int:
        """Hardware Error Status (address 70) of one servo: 0, or HW_* bits of :mod:`hardware.protocol`."""
        return self._read(dxl_id, ADDR_HARDWARE_ERROR, 1, f"read hardware error status of ID {dxl_id}",
                          alert="ignore")

    def _raise_fault(self, dxl_id: int) -> None:
        status = self.hardware_error(dxl_id)
        raise ServoFaultError(dxl_id, self._names[dxl_id], status or p.ERRBIT_ALERT)

    def check_faults(self) -> None:
        for dxl_id in self.config.ids:
            if status := self.hardware_error(dxl_id):
                raise ServoFaultError(dxl_id, self._names[dxl_id], status)

    def reboot(self, ids: Sequence[int] | None = None) -> None:
        """Send the Reboot instruction (0x08) to ``ids`` (default: all), which clears a hardware error.

        The servos come back with torque off and their RAM at factory values, so the profile limits are
        written again. Raises :class:`ServoFaultError` if the error is still there after the reboot.
        """
        ids = list(self.config.ids if ids is None else ids)
        for dxl_id in ids:
            if dxl_id not in self._names:
                raise ValueError(f"ids: {dxl_id} is not one of arm.ids {list(self.config.ids)}")
            self._call(f"reboot ID {dxl_id}", lambda i=dxl_id: (None, *self._ph.reboot(self._port, i)), dxl_id,
                       alert="ignore")
        time.sleep(0.5)  # the servo answers again about 0.3 s after a reboot
        for dxl_id in ids:
            if status := self.hardware_error(dxl_id):
                raise ServoFaultError(dxl_id, self._names[dxl_id], status)
            self._write_profile(dxl_id)
        self._torque_on = False

    def _write_profile(self, dxl_id: int) -> None:
        velocity, acceleration = profile_units(self.config.max_velocity, self.config.max_acceleration)
        self._write(dxl_id, ADDR_PROFILE_ACCELERATION, 4, acceleration, f"write profile acceleration of ID {dxl_id}")
        self._write(dxl_id, ADDR_PROFILE_VELOCITY, 4, velocity, f"write profile velocity of ID {dxl_id}")

    def _check_servos(self, full: bool = True) -> None:
        cfg = self.config
        for j, dxl_id in enumerate(cfg.ids):
            model = self._call(f"ping ID {dxl_id}", lambda i=dxl_id: self._ph.ping(self._port, i), dxl_id,
                               alert="ignore")
            if cfg.model_number is not None and model != cfg.model_number:
                raise BusError(
                    f"ID {dxl_id} is model {model}, expected {cfg.model_number} (XL330-M288); "
                    "set arm.model_number (or null to skip the check)"
                )
            if not full:
                continue
            if status := self.hardware_error(dxl_id):
                raise ServoFaultError(dxl_id, self._names[dxl_id], status)
            mode = self._read1(dxl_id, ADDR_OPERATING_MODE, f"read operating mode of ID {dxl_id}")
            drive = self._read1(dxl_id, ADDR_DRIVE_MODE, f"read drive mode of ID {dxl_id}")
            if mode != POSITION_CONTROL_MODE or drive & DRIVE_MODE_TIME_BASED:
                self._write1(dxl_id, ADDR_TORQUE_ENABLE, 0, f"torque off ID {dxl_id}")
            if mode != POSITION_CONTROL_MODE:
                self._write1(dxl_id, ADDR_OPERATING_MODE, POSITION_CONTROL_MODE,
                             f"set position mode on ID {dxl_id}")
            if drive & DRIVE_MODE_TIME_BASED:  # Profile Velocity/Acceleration must be rev/min, not ms
                self._write1(dxl_id, ADDR_DRIVE_MODE, drive & ~DRIVE_MODE_TIME_BASED,
                             f"set velocity-based profile on ID {dxl_id}")
            hi = self._read(dxl_id, ADDR_MAX_POSITION_LIMIT, 4, f"read max position limit of ID {dxl_id}")
            lo = self._read(dxl_id, ADDR_MIN_POSITION_LIMIT, 4, f"read min position limit of ID {dxl_id}")
            want = cfg.tick_range(j)
            if want[0] < lo or want[1] > hi:
                raise ValueError(
                    f"arm.limits[{j}] = [{cfg.limits[j][0]:.4f}, {cfg.limits[j][1]:.4f}] rad ({cfg.joint_names[j]}, "
                    f"ID {dxl_id}) is ticks [{want[0]}, {want[1]}], outside the servo's EEPROM Min/Max Position "
                    f"Limit [{lo}, {hi}] (addresses 52/48); narrow arm.limits or widen the servo's limits in "
                    "Dynamixel Wizard"
                )
            self._write_profile(dxl_id)

    # -- ServoBus --------------------------------------------------------------------------------------------

    def enable_torque(self) -> None:
        """Torque on, holding where the joints are: Goal Position is first set to the present position, so an
        old goal left in the register (the arm sagged after the last torque-off) cannot make it jump."""
        replies = self.sync_read(ADDR_PRESENT_POSITION, 4, "sync read present position")
        self._writer.clearParam()
        for dxl_id in self.config.ids:
            self._writer.addParam(dxl_id, list(replies[dxl_id][0].to_bytes(4, "little")))
        self._call("sync write goal position", lambda: (None, self._writer.txPacket(), 0))
        self._goal = None  # the next move starts from the measured pose
        for dxl_id in self.config.ids:
            self._write1(dxl_id, ADDR_TORQUE_ENABLE, 1, f"torque on ID {dxl_id}")
        self._torque_on = True

    def disable_torque(self) -> None:
        """Torque off on every servo; tries them all even if one fails, then raises the first error.

        A reply carrying the alert bit is a success: a shut-down servo is already limp.
        """
        first: BaseException | None = None
        for dxl_id in self.config.ids:
            try:
                self._write(dxl_id, ADDR_TORQUE_ENABLE, 1, 0, f"torque off ID {dxl_id}", alert="ignore")
            except BusError as e:
                first = first or e
        self._torque_on = False
        if first is not None:
            raise first

    def sync_read(self, address: int, size: int, what: str) -> dict[int, tuple[int, int]]:
        """One Sync Read (0x82) of ``size`` bytes at ``address``: {ID: (unsigned value, error byte)}.

        The SDK's GroupSyncRead drops each status packet's error byte, so the packets are read one by one.
        """
        ids = list(self.config.ids)

        def txrx() -> tuple[dict[int, tuple[int, int]] | None, int, int]:
            result = self._ph.syncReadTx(self._port, address, size, ids, len(ids), False)
            if result != self._sdk.COMM_SUCCESS:
                return None, result, 0
            out = {}
            for dxl_id in ids:
                data, result, error = self._ph.readRx(self._port, dxl_id, size)
                if result != self._sdk.COMM_SUCCESS:
                    return None, result, 0
                if len(data) != size and not error:
                    return None, self._sdk.COMM_RX_CORRUPT, 0
                out[dxl_id] = (int.from_bytes(bytes(data), "little") if len(data) == size else 0, error)
            return out, result, 0

        replies = self._call(what, txrx)
        for dxl_id, (_, error) in replies.items():
            if error & p.ERRBIT_ALERT:
                self._raise_fault(dxl_id)
        for dxl_id, (_, error) in replies.items():
            if error:
                raise BusError(f"{what}: ID {dxl_id} reported {self._ph.getRxPacketError(error)} (error {error})")
        return replies

    def read_positions(self) -> np.ndarray:
        replies = self.sync_read(ADDR_PRESENT_POSITION, 4, "sync read present position")
        ticks = [v - (1 << 32) if v >= 1 << 31 else v for v, _ in (replies[i] for i in self.config.ids)]
        return self.config.to_radians(ticks)

    def _send_goals(self, q: np.ndarray) -> None:
        self._writer.clearParam()
        for dxl_id, t in zip(self.config.ids, self.config.to_ticks(q), strict=True):
            self._writer.addParam(dxl_id, list(int(t).to_bytes(4, "little", signed=True)))
        self._call("sync write goal position", lambda: (None, self._writer.txPacket(), 0))

    def read_moving(self) -> np.ndarray:
        """Moving flags (n,) bool, one read per servo."""
        return np.array(
            [bool(self._read1(i, ADDR_MOVING, f"read moving flag of ID {i}")) for i in self.config.ids]
        )

    # -- safety ----------------------------------------------------------------------------------------------

    def _install_signal_handlers(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return

        def handler(signum: int, frame: object) -> None:
            raise SystemExit(128 + signum)

        for sig in (signal.SIGTERM, signal.SIGHUP):
            self._prev_handlers[sig] = signal.signal(sig, handler)

    def _emergency_off(self) -> None:
        if self._open:
            try:
                self.disable_torque()
            except Exception as e:  # the caller's own error (if any) is the one to raise
                warnings.warn(f"could not turn torque off: {e}; power the arm down", stacklevel=2)
            self._release()

    def _release(self) -> None:
        atexit.unregister(self._emergency_off)
        for sig, prev in self._prev_handlers.items():
            if threading.current_thread() is threading.main_thread():
                signal.signal(sig, prev)
        self._prev_handlers.clear()
        if self._open:
            self._port.closePort()
            self._open = False

    def close(self) -> None:
        if not self._open:
            return
        try:
            self.disable_torque()
        finally:
            self._release()

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:  # keep the original exception; a failing torque-off must not hide it
            self._emergency_off()
