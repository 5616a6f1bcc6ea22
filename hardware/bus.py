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
import os
import signal
import threading
import time
import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numpy as np

from hardware.config import ArmConfig, check_within_limits

# XL330-M288 control table, Protocol 2.0 (ROBOTIS e-manual)
ADDR_MODEL_NUMBER = 0  # 2 bytes, 1200 for XL330-M288
ADDR_OPERATING_MODE = 11  # 1 byte, 3 = position control (EEPROM: write with torque off)
ADDR_TORQUE_ENABLE = 64  # 1 byte
ADDR_HARDWARE_ERROR = 70  # 1 byte
ADDR_GOAL_POSITION = 116  # 4 bytes
ADDR_MOVING = 122  # 1 byte
ADDR_PRESENT_POSITION = 132  # 4 bytes, signed
POSITION_CONTROL_MODE = 3


class BusError(RuntimeError):
    """The bus answered, but wrongly (corrupt packets after every retry, or a servo reported an error)."""


class BusTimeoutError(BusError, TimeoutError):
    """No answer: the servo is unpowered, unplugged, or has another ID or baud rate."""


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

    def write_goals(self, q: np.ndarray) -> None:
        """Command all joints at once; ValueError (and nothing sent) if any goal is outside the limits."""
        q = check_within_limits(q, self.limits, self.config.joint_names)
        self._send_goals(q)
        self._goal = q.copy()

    def _now(self) -> float:
        return time.monotonic()

    def _sleep(self, seconds: float) -> None:
        time.sleep(seconds)

    def wait_until_settled(self, tol: float | None = None, timeout: float | None = None) -> np.ndarray:
        """Poll until every joint is within ``tol`` rad of its goal; return the measured angles (n,).

        Raises TimeoutError naming the joints still off after ``timeout`` seconds (defaults from the config).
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
                off = ", ".join(
                    f"joint {j} ({self.config.joint_names[j]}) off by {err[j]:.4f} rad"
                    for j in np.flatnonzero(err > tol)
                )
                raise TimeoutError(f"arm did not settle within {timeout} s (tol {tol} rad): {off}")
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
    """XL330-M288 servos on one U2D2 / USB serial port, Protocol 2.0, group sync read and write.

    Opening pings every ID (checking the model number when ``config.model_number`` is set) and switches a
    servo to position-control mode if it is in another mode. Torque stays off until :meth:`enable_torque`.
    """

    def __init__(self, config: ArmConfig) -> None:
        super().__init__(config)
        sdk = _import_sdk()
        self._sdk = sdk
        if config.port.startswith("/dev/") and not os.path.exists(config.port):
            raise FileNotFoundError(f"serial port {config.port} does not exist (is the U2D2 plugged in?)")
        self._port = sdk.PortHandler(config.port)
        self._ph = sdk.PacketHandler(2.0)
        try:
            opened = self._port.openPort() and self._port.setBaudRate(config.baudrate)
        except Exception as e:  # pyserial raises SerialException (an OSError) with its own text
            raise ConnectionError(f"cannot open serial port {config.port}: {e}") from e
        if not opened:
            raise ConnectionError(f"cannot open serial port {config.port} at {config.baudrate} baud")
        self._open = True
        self._torque_on = False
        self._prev_handlers: dict[int, Any] = {}
        atexit.register(self._emergency_off)
        self._install_signal_handlers()
        try:
            self._reader = sdk.GroupSyncRead(self._port, self._ph, ADDR_PRESENT_POSITION, 4)
            self._writer = sdk.GroupSyncWrite(self._port, self._ph, ADDR_GOAL_POSITION, 4)
            for dxl_id in config.ids:
                self._reader.addParam(dxl_id)
            self._check_servos()
        except BaseException:
            self._release()
            raise

    # -- low level -----------------------------------------------------------------------------------------

    def _call(self, what: str, fn: Callable[[], tuple[Any, int, int]]) -> Any:
        """One SDK transaction with bounded retries; its value, or BusError / BusTimeoutError."""
        sdk = self._sdk
        results = []
        for _ in range(self.config.retries + 1):
            self._port.is_using = False  # left set by the SDK when a transfer was interrupted
            value, result, error = fn()
            if result == sdk.COMM_SUCCESS:
                if error:
                    text = self._ph.getRxPacketError(error)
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

    def _write1(self, dxl_id: int, address: int, value: int, what: str) -> None:
        self._call(what, lambda: (None, *self._ph.write1ByteTxRx(self._port, dxl_id, address, value)))

    def _read1(self, dxl_id: int, address: int, what: str) -> int:
        return self._call(what, lambda: self._ph.read1ByteTxRx(self._port, dxl_id, address))

    def _check_servos(self) -> None:
        for dxl_id in self.config.ids:
            model = self._call(f"ping ID {dxl_id}", lambda i=dxl_id: self._ph.ping(self._port, i))
            if self.config.model_number is not None and model != self.config.model_number:
                raise BusError(
                    f"ID {dxl_id} is model {model}, expected {self.config.model_number} (XL330-M288); "
                    "set arm.model_number (or null to skip the check)"
                )
            mode = self._read1(dxl_id, ADDR_OPERATING_MODE, f"read operating mode of ID {dxl_id}")
            if mode != POSITION_CONTROL_MODE:
                self._write1(dxl_id, ADDR_TORQUE_ENABLE, 0, f"torque off ID {dxl_id}")
                self._write1(dxl_id, ADDR_OPERATING_MODE, POSITION_CONTROL_MODE,
                             f"set position mode on ID {dxl_id}")

    # -- ServoBus --------------------------------------------------------------------------------------------

    def enable_torque(self) -> None:
        for dxl_id in self.config.ids:
            self._write1(dxl_id, ADDR_TORQUE_ENABLE, 1, f"torque on ID {dxl_id}")
        self._torque_on = True

    def disable_torque(self) -> None:
        """Torque off on every servo; tries them all even if one fails, then raises the first error."""
        first: BaseException | None = None
        for dxl_id in self.config.ids:
            try:
                self._write1(dxl_id, ADDR_TORQUE_ENABLE, 0, f"torque off ID {dxl_id}")
            except BusError as e:
                first = first or e
        self._torque_on = False
        if first is not None:
            raise first

    def read_positions(self) -> np.ndarray:
        def txrx() -> tuple[None, int, int]:
            return None, self._reader.txRxPacket(), 0

        self._call("sync read present position", txrx)
        ticks = []
        for dxl_id in self.config.ids:
            if not self._reader.isAvailable(dxl_id, ADDR_PRESENT_POSITION, 4):
                raise BusError(f"sync read present position: no data from ID {dxl_id}")
            v = self._reader.getData(dxl_id, ADDR_PRESENT_POSITION, 4)
            ticks.append(v - (1 << 32) if v >= 1 << 31 else v)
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
