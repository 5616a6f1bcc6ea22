"""The Dynamixel XL330 servo bus (Protocol 2.0 over a U2D2): control table, connect-time checks, faults.

It implements :class:`hardware.servo.ServoBus` (limits, limited motion, settle and fault rules live there).
A silent bus raises :class:`BusTimeoutError` after a bounded number of retries instead of hanging;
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
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hardware import protocol as p
from hardware.config import ArmConfig
from hardware.servo import BusError, BusTimeoutError, ServoBus, ServoFaultError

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
VELOCITY_UNIT = 0.229 * 2 * math.pi / 60  # rad/s per Profile Velocity unit
ACCELERATION_UNIT = 214.577 * 2 * math.pi / 3600  # rad/s^2 per Profile Acceleration unit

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
    Velocity and Profile Acceleration of each servo are written from its joint's ``arm.max_velocity`` /
    ``arm.max_acceleration``.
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
        j = self.config.ids.index(dxl_id)
        velocity, acceleration = profile_units(float(self.config.velocity_limits[j]),
                                               float(self.config.acceleration_limits[j]))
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
