"""The Dynamixel XL330 servo bus (Protocol 2.0 over a U2D2): control table, connect-time checks, faults.

It implements :class:`hardware.servo.ServoBus` (limits, limited motion, plausible reads, settle and fault rules
live there). Every transaction is retried a bounded number of times and every failure names the servo, its
joint and what to do (:mod:`hardware.faults`): no reply, replies that are corrupt every time, an error number,
a shutdown; a Sync Read reports each of its servos' failures, not only the first. Whatever the serial layer
raises (``OSError``, ``termios.error``, ``SerialException``) is a :class:`~hardware.faults.PortLostError`.
Torque goes off, tried on every servo (the port reopened once if it failed), when the bus is closed, when the
``with`` block ends by an exception (whose message then names the servos torque-off did not reach), at
interpreter exit, and on SIGTERM/SIGHUP (which are turned into ``SystemExit`` so the ``with`` block unwinds;
Ctrl-C already raises ``KeyboardInterrupt``). SIGKILL cannot be caught: the servos then hold their last goal
with torque on.

``dynamixel_sdk`` is imported only when a :class:`DynamixelBus` is created.
"""

from __future__ import annotations

import atexit
import contextlib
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
from hardware.faults import (
    BusError,
    BusTimeoutError,
    CorruptReplyError,
    ErrorReplyError,
    NoReplyError,
    PortLostError,
    ServoError,
    ServoFaultError,
    TorqueOffError,
    one_or_all,
    with_torque_report,
)
from hardware.servo import ServoBus

__all__ = ["BusError", "BusTimeoutError", "DynamixelBus", "ServoFaultError", "latency_timer_ms", "profile_units"]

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
CORRUPT = "corrupt"  # a status packet that came back damaged (bad CRC, cut short)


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
    ``arm.limits`` inside the servo's EEPROM Min/Max Position Limit (read until two reads agree; refused
    otherwise). Then Profile Velocity and Profile Acceleration of each servo are written from its joint's
    ``arm.max_velocity`` / ``arm.max_acceleration``, and every joint must be inside ``arm.limits`` (two agreeing
    reads; :class:`~hardware.faults.OutOfLimitsError` otherwise, checked again at torque-on). Torque stays off
    until :meth:`enable_torque`; a failure while opening tries torque-off on every servo too. ``check=False``
    only pings (for ``hardware.calibrate`` and ``hardware.reboot``, which move nothing and must reach a servo
    that is in a fault).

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
        self._prev_handlers: dict[int, Any] = {}
        self._names = dict(zip(config.ids, config.joint_names, strict=True))
        atexit.register(self._emergency_off)
        self._install_signal_handlers()
        try:
            self._writer = sdk.GroupSyncWrite(self._port, self._ph, ADDR_GOAL_POSITION, 4)
            self._check_servos(full=check)
        except BaseException as err:
            off = self._try_torque_off()
            self._release()
            reported = with_torque_report(err, off)
            if reported is err:
                raise
            raise reported from err

    # -- low level -----------------------------------------------------------------------------------------

    def _serial(self, what: str, fn: Callable[[], Any]) -> Any:
        """``fn()``, one call into the SDK; whatever its serial layer raises becomes :class:`PortLostError`."""
        try:
            return fn()
        except Exception as e:  # OSError, termios.error, serial.SerialException, ...: the port is gone
            raise PortLostError(self.config.port, what, e) from e

    def _before_retry(self, what: str) -> None:
        time.sleep(0.002)  # let the rest of a broken reply arrive, then drop it
        self._serial(what, self._port.clearPort)

    def _failure(self, dxl_id: int, what: str, outcomes: Sequence[tuple[int, int]]) -> BusError:
        """The error for a servo whose every attempt at ``what`` failed; ``outcomes``: (SDK result, error byte)
        of each attempt. A servo that answered with an error number refuses; one that answered corrupt at least
        once is there behind noise; one that never answered is silent."""
        sdk = self._sdk
        joint = self._names[dxl_id]
        refusals = [error for result, error in outcomes if result == sdk.COMM_SUCCESS and error]
        if refusals:
            return ErrorReplyError(dxl_id, joint, what, refusals[-1])
        results = [result for result, _ in outcomes]
        if any(r not in (sdk.COMM_RX_TIMEOUT, sdk.COMM_RX_CORRUPT) for r in results):
            failed = next(r for r in results if r not in (sdk.COMM_RX_TIMEOUT, sdk.COMM_RX_CORRUPT))
            return PortLostError(self.config.port, what, RuntimeError(self._ph.getTxRxResult(failed)))
        if sdk.COMM_RX_CORRUPT in results:
            return CorruptReplyError(dxl_id, joint, what, len(outcomes))
        return NoReplyError(dxl_id, joint, what, len(outcomes), self.config.baudrate)

    def _call(
        self, dxl_id: int, what: str, fn: Callable[[], tuple[Any, int, int]], alert: str = "fault",
    ) -> Any:
        """One instruction to servo ``dxl_id`` with bounded retries; the value of its first clean reply.

        ``fn``: one SDK transaction, returning (value, result, error byte). ``alert``: what a reply with the
        alert bit means: ``"fault"`` (read address 70 and raise :class:`ServoFaultError`) or ``"ignore"`` (the
        reply is still a success: torque-off, reading 70, ping, reboot). A reply with an error number, a
        corrupt one or none is retried; after the last attempt the servo is named (:meth:`_failure`).
        """
        sdk = self._sdk
        outcomes: list[tuple[int, int]] = []
        for attempt in range(self.config.retries + 1):
            if attempt:
                self._before_retry(what)
            self._port.is_using = False  # left set by the SDK when a transfer was interrupted
            value, result, error = self._serial(what, fn)
            if result == sdk.COMM_SUCCESS:
                if error & p.ERRBIT_ALERT:  # the hardware error explains whatever else the reply says
                    if alert == "ignore":
                        return value
                    raise self._fault(dxl_id)
                if not error:
                    return value
            outcomes.append((result, error))
        raise self._failure(dxl_id, what, outcomes)

    def _write(self, dxl_id: int, address: int, size: int, value: int, what: str, alert: str = "fault") -> None:
        fn = {1: self._ph.write1ByteTxRx, 2: self._ph.write2ByteTxRx, 4: self._ph.write4ByteTxRx}[size]
        self._call(dxl_id, what, lambda: (None, *fn(self._port, dxl_id, address, value)), alert)

    def _read(self, dxl_id: int, address: int, size: int, what: str, alert: str = "fault") -> int:
        fn = {1: self._ph.read1ByteTxRx, 2: self._ph.read2ByteTxRx, 4: self._ph.read4ByteTxRx}[size]
        return self._call(dxl_id, what, lambda: fn(self._port, dxl_id, address), alert)

    def _read_agreed(self, dxl_id: int, address: int, size: int, what: str) -> int:
        """A register that gates a safety check, read until two reads in a row agree (a glitch is read again)."""
        values = [self._read(dxl_id, address, size, what)]
        for _ in range(self.config.retries + 1):
            values.append(self._read(dxl_id, address, size, what))
            if values[-1] == values[-2]:
                return values[-1]
        raise ServoError(dxl_id, self._names[dxl_id], f"its reads of {what} disagree: {values}",
                         "reseat its cable and power-cycle the arm; then run the same command again")

    def _write1(self, dxl_id: int, address: int, value: int, what: str) -> None:
        self._write(dxl_id, address, 1, value, what)

    def _read1(self, dxl_id: int, address: int, what: str) -> int:
        return self._read(dxl_id, address, 1, what)

    def hardware_error(self, dxl_id: int) -> int:
        """Hardware Error Status (address 70) of one servo: 0, or HW_* bits of :mod:`hardware.protocol`."""
        return self._read(dxl_id, ADDR_HARDWARE_ERROR, 1, "read hardware error status (address 70)",
                          alert="ignore")

    def _fault(self, dxl_id: int) -> ServoFaultError:
        """The shutdown of a servo whose reply carried the alert bit, with its Hardware Error Status."""
        try:
            status = self.hardware_error(dxl_id)
        except PortLostError:
            raise
        except BusError:  # it said it is in shutdown but not why
            status = 0
        return ServoFaultError(dxl_id, self._names[dxl_id], status or p.ERRBIT_ALERT)

    def check_faults(self) -> None:
        """Read every servo's Hardware Error Status; raise every fault found (and every servo that did not
        answer), one :class:`ServoFaultError` or a :class:`~hardware.faults.MultiServoError` for several."""
        errors: list[ServoError] = []
        for dxl_id in self.config.ids:
            try:
                status = self.hardware_error(dxl_id)
            except ServoError as e:
                errors.append(e)
                continue
            if status:
                errors.append(ServoFaultError(dxl_id, self._names[dxl_id], status))
        if errors:
            raise one_or_all(errors)

    def reboot(self, ids: Sequence[int] | None = None) -> None:
        """Send the Reboot instruction (0x08) to ``ids`` (default: all), which clears a hardware error.

        The servos come back with torque off and their RAM at factory values, so the profile limits are
        written again. Raises :class:`ServoFaultError` if the error is still there after the reboot.
        """
        ids = list(self.config.ids if ids is None else ids)
        for dxl_id in ids:
            if dxl_id not in self._names:
                raise ValueError(f"ids: {dxl_id} is not one of arm.ids {list(self.config.ids)}")
            self._call(dxl_id, "reboot", lambda i=dxl_id: (None, *self._ph.reboot(self._port, i)), alert="ignore")
        time.sleep(0.5)  # the servo answers again about 0.3 s after a reboot
        for dxl_id in ids:
            if status := self.hardware_error(dxl_id):
                raise ServoFaultError(dxl_id, self._names[dxl_id], status)
            self._write_profile(dxl_id)
        self._goal = None

    def _write_profile(self, dxl_id: int) -> None:
        j = self.config.ids.index(dxl_id)
        velocity, acceleration = profile_units(float(self.config.velocity_limits[j]),
                                               float(self.config.acceleration_limits[j]))
        self._write(dxl_id, ADDR_PROFILE_ACCELERATION, 4, acceleration, "write profile acceleration")
        self._write(dxl_id, ADDR_PROFILE_VELOCITY, 4, velocity, "write profile velocity")

    def _check_servos(self, full: bool = True) -> None:
        cfg = self.config
        for j, dxl_id in enumerate(cfg.ids):
            model = self._call(dxl_id, "ping", lambda i=dxl_id: self._ph.ping(self._port, i), alert="ignore")
            if cfg.model_number is not None and model != cfg.model_number:
                raise BusError(
                    f"ID {dxl_id} is model {model}, expected {cfg.model_number} (XL330-M288); "
                    "set arm.model_number (or null to skip the check)"
                )
            if not full:
                continue
            if status := self.hardware_error(dxl_id):
                raise ServoFaultError(dxl_id, self._names[dxl_id], status)
            mode = self._read1(dxl_id, ADDR_OPERATING_MODE, "read operating mode")
            drive = self._read1(dxl_id, ADDR_DRIVE_MODE, "read drive mode")
            if mode != POSITION_CONTROL_MODE or drive & DRIVE_MODE_TIME_BASED:
                self._write1(dxl_id, ADDR_TORQUE_ENABLE, 0, "torque off")
            if mode != POSITION_CONTROL_MODE:
                self._write1(dxl_id, ADDR_OPERATING_MODE, POSITION_CONTROL_MODE, "set position mode")
            if drive & DRIVE_MODE_TIME_BASED:  # Profile Velocity/Acceleration must be rev/min, not ms
                self._write1(dxl_id, ADDR_DRIVE_MODE, drive & ~DRIVE_MODE_TIME_BASED, "set velocity-based profile")
            hi = self._read_agreed(dxl_id, ADDR_MAX_POSITION_LIMIT, 4, "max position limit (address 48)")
            lo = self._read_agreed(dxl_id, ADDR_MIN_POSITION_LIMIT, 4, "min position limit (address 52)")
            want = cfg.tick_range(j)
            if want[0] < lo or want[1] > hi:
                raise ValueError(
                    f"arm.limits[{j}] = [{cfg.limits[j][0]:.4f}, {cfg.limits[j][1]:.4f}] rad ({cfg.joint_names[j]}, "
                    f"ID {dxl_id}) is ticks [{want[0]}, {want[1]}], outside the servo's EEPROM Min/Max Position "
                    f"Limit [{lo}, {hi}] (addresses 52/48); narrow arm.limits or widen the servo's limits in "
                    "Dynamixel Wizard"
                )
            self._write_profile(dxl_id)
        if full:
            self.hold_pose()  # refuses a joint outside arm.limits (so outside the EEPROM limits) now, not at torque-on

    # -- ServoBus --------------------------------------------------------------------------------------------

    def _torque_on(self) -> None:
        for dxl_id in self.config.ids:
            self._write1(dxl_id, ADDR_TORQUE_ENABLE, 1, "torque on")

    def _torque_off(self) -> None:
        """Torque off on every servo, each tried even if another fails (the port reopened once if it failed);
        :class:`TorqueOffError` names the servos it did not reach. A reply carrying the alert bit is a success:
        a shut-down servo is already limp."""
        unreachable: dict[int, str] = {}
        reopened = False
        for dxl_id in self.config.ids:
            while True:
                try:
                    self._write(dxl_id, ADDR_TORQUE_ENABLE, 1, 0, "torque off", alert="ignore")
                except PortLostError as e:
                    if not reopened:
                        reopened = True
                        if self._reopen():
                            continue
                    unreachable[dxl_id] = e.short
                except BusError as e:
                    unreachable[dxl_id] = e.short
                break
        if unreachable:
            raise TorqueOffError(unreachable, self._names)

    def _try_torque_off(self) -> TorqueOffError | None:
        """Torque off on every servo; the servos it did not reach, or None."""
        try:
            self.disable_torque()
        except TorqueOffError as off:
            return off
        return None

    def _reopen(self) -> bool:
        """Close and open the serial port again (after it failed); whether it opened."""
        with contextlib.suppress(Exception):
            self._port.closePort()
        self._port.is_open = False
        try:
            return bool(self._port.setBaudRate(self.config.baudrate))
        except Exception:  # the device is gone
            return False

    def _sync_read_once(self, address: int, size: int, ids: list[int]) -> tuple[int, dict[int, Any]]:
        """One Sync Read (0x82) of ``ids``: (SDK result of sending it, {ID: (value, error byte) or CORRUPT}).

        The status packets are read one by one, whichever ID each carries, until every ID has sent one or the
        packet timeout passes: the SDK's GroupSyncRead drops each packet's error byte, and its readRx would take
        a silent servo's timeout for the servos after it too.
        """
        sdk, port = self._sdk, self._port
        result = self._ph.syncReadTx(port, address, size, ids, len(ids), False)
        if result != sdk.COMM_SUCCESS:
            return result, {}
        replies: dict[int, Any] = {}
        while not all(i in replies for i in ids):
            rx, result = self._ph.rxPacket(port, False)
            if result == sdk.COMM_SUCCESS and rx[4] in ids:
                data, error = bytes(rx[9 : 9 + size]), rx[8]
                replies[rx[4]] = (int.from_bytes(data, "little"), error) if len(data) == size or error else CORRUPT
            elif result == sdk.COMM_RX_CORRUPT and len(rx) > 4 and list(rx[:3]) == [0xFF, 0xFF, 0xFD]:
                replies.setdefault(rx[4], CORRUPT)
            elif result != sdk.COMM_SUCCESS:
                break  # the packet timeout passed: whoever did not answer is silent
        port.is_using = False
        return sdk.COMM_SUCCESS, replies

    def sync_read(self, address: int, size: int, what: str) -> dict[int, int]:
        """``size`` bytes at ``address`` of every servo by Sync Read: {ID: unsigned value}.

        A servo whose reply was missing, corrupt or carried an error number is read again, alone (a silent servo
        may keep the servos after it in the Sync Read from answering), up to ``arm.retries`` times; then every
        servo still without a value is reported (:meth:`_failure`), together with every servo whose reply carried
        the alert bit (:class:`ServoFaultError`).
        """
        sdk = self._sdk
        ids = list(self.config.ids)
        values: dict[int, int] = {}
        faulted: list[int] = []
        outcomes: dict[int, list[tuple[int, int]]] = {i: [] for i in ids}
        pending = ids
        for attempt in range(self.config.retries + 1):
            if attempt:
                self._before_retry(what)
            sent: dict[int, int] = {}
            replies: dict[int, Any] = {}
            for group in [pending] if attempt == 0 else [[i] for i in pending]:
                self._port.is_using = False
                result, got = self._serial(what, lambda ask=group: self._sync_read_once(address, size, ask))
                sent.update(dict.fromkeys(group, result))
                replies.update(got)
            for dxl_id in pending:
                reply = replies.get(dxl_id)
                if sent[dxl_id] != sdk.COMM_SUCCESS:
                    outcomes[dxl_id].append((sent[dxl_id], 0))
                elif reply is None:
                    outcomes[dxl_id].append((sdk.COMM_RX_TIMEOUT, 0))
                elif reply == CORRUPT:
                    outcomes[dxl_id].append((sdk.COMM_RX_CORRUPT, 0))
                elif reply[1] & p.ERRBIT_ALERT:
                    faulted.append(dxl_id)
                elif reply[1]:
                    outcomes[dxl_id].append((sdk.COMM_SUCCESS, reply[1]))
                else:
                    values[dxl_id] = reply[0]
            pending = [i for i in pending if i not in values and i not in faulted]
            if not pending:
                break
        errors: list[BusError] = []
        for dxl_id in ids:
            if dxl_id in faulted:
                errors.append(self._fault(dxl_id))
            elif dxl_id not in values:
                errors.append(self._failure(dxl_id, what, outcomes[dxl_id]))
        port_lost = [e for e in errors if isinstance(e, PortLostError)]
        if port_lost:
            raise port_lost[0]
        if errors:
            raise one_or_all(errors)  # type: ignore[arg-type]
        return values

    def read_positions(self) -> np.ndarray:
        replies = self.sync_read(ADDR_PRESENT_POSITION, 4, "sync read present position")
        ticks = [v - (1 << 32) if v >= 1 << 31 else v for v in (replies[i] for i in self.config.ids)]
        return self.config.to_radians(ticks)

    def _send_goals(self, q: np.ndarray) -> None:
        what = "sync write goal position"
        self._writer.clearParam()
        for dxl_id, t in zip(self.config.ids, self.config.to_ticks(q), strict=True):
            self._writer.addParam(dxl_id, list(int(t).to_bytes(4, "little", signed=True)))
        results = []
        for attempt in range(self.config.retries + 1):
            if attempt:
                self._before_retry(what)
            self._port.is_using = False
            result = self._serial(what, self._writer.txPacket)
            if result == self._sdk.COMM_SUCCESS:
                return
            results.append(result)
        raise PortLostError(self.config.port, what, RuntimeError(self._ph.getTxRxResult(results[-1])))

    def read_moving(self) -> np.ndarray:
        """Moving flags (n,) bool, one read per servo."""
        return np.array([bool(self._read1(i, ADDR_MOVING, "read moving flag")) for i in self.config.ids])

    # -- safety ----------------------------------------------------------------------------------------------

    def _install_signal_handlers(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return

        def handler(signum: int, frame: object) -> None:
            raise SystemExit(128 + signum)

        for sig in (signal.SIGTERM, signal.SIGHUP):
            self._prev_handlers[sig] = signal.signal(sig, handler)

    def _emergency_off(self) -> None:
        """At interpreter exit: torque off, a warning naming the servos it did not reach."""
        if self._open:
            off = self._try_torque_off()
            if off is not None:
                warnings.warn(str(off), stacklevel=2)
            self._release()

    def _release(self) -> None:
        atexit.unregister(self._emergency_off)
        for sig, prev in self._prev_handlers.items():
            if threading.current_thread() is threading.main_thread():
                signal.signal(sig, prev)
        self._prev_handlers.clear()
        if self._open:
            with contextlib.suppress(Exception):  # a port that is gone cannot be closed cleanly
                self._port.closePort()
            self._open = False

    def close(self) -> None:
        """Torque off on every servo (:class:`TorqueOffError` names those it did not reach), then release."""
        if not self._open:
            return
        try:
            self.disable_torque()
        finally:
            self._release()

    def __exit__(self, exc_type: object, exc: BaseException | None = None, *rest: object) -> None:
        if exc is None:
            self.close()
            return
        # keep the original exception; it gains the servos torque-off did not reach, if any
        off = self._try_torque_off() if self._open else None
        self._release()
        reported = with_torque_report(exc, off)
        if reported is not exc:
            raise reported from exc
