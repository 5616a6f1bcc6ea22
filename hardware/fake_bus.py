"""A fake Dynamixel bus on a pseudo-terminal, for tests that exercise the unmodified ``dynamixel_sdk``.

:class:`FakeDynamixelBus` opens a pty pair and serves simulated XL330-M288 servos on the master side from a
background thread, speaking real Protocol 2.0 (ping, read, write, sync read, sync write, reboot; CRC, byte
stuffing, status packets). ``dynamixel_sdk.PortHandler(fake.port)`` opens the slave path like a real U2D2.
Servos move towards their goal at a finite speed while torque is on, no faster than their Profile Velocity
(address 112) when one is set. For failure tests the bus can go silent (no replies), corrupt the next replies
(bad CRC), or shut a servo down as a real XL330 does (:meth:`FakeDynamixelBus.inject_fault`: the Hardware
Error Status bit is set at address 70, torque drops and stays off until a reboot, and every status packet of
that servo carries the alert bit, bit 7 of its error byte). Every instruction packet received is kept in
:attr:`packets`, with its arrival time (``time.monotonic()``) in :attr:`packet_times`.
"""

from __future__ import annotations

import contextlib
import os
import select
import threading
import time
import tty
from collections.abc import Iterable

from hardware import protocol as p

MODEL_XL330_M288 = 1200
TABLE_SIZE = 147
EEPROM_END = 64  # addresses below are writable only with torque off
WRITABLE_RAM = set(range(64, 66)) | set(range(68, 69)) | set(range(76, 92)) | set(range(98, 120))
WRITABLE_EEPROM = (
    set(range(7, 13)) | set(range(20, 28)) | set(range(31, 40)) | set(range(44, 56)) | {60, 62, 63}
)


class FakeServo:
    """One simulated XL330-M288: a control table plus a position that moves towards the goal."""

    def __init__(self, dxl_id: int, position: int = 2048, speed: float = 20000.0) -> None:
        self.table = bytearray(TABLE_SIZE)
        self._put(0, 2, MODEL_XL330_M288)
        self._put(6, 1, 52)  # firmware version
        self._put(7, 1, dxl_id)
        self._put(8, 1, 1)  # 57600 baud
        self._put(9, 1, 250)  # return delay
        self._put(11, 1, 3)  # position control
        self._put(13, 1, 2)  # protocol 2.0
        self._put(24, 4, 10)  # moving threshold
        self._put(48, 4, 4095)  # max position limit
        self._put(52, 4, 0)  # min position limit
        self._put(68, 1, 2)  # status return level: reply to everything
        self._put(116, 4, position)
        self.speed = speed  # ticks per second
        self.position = float(position)
        self.goal_writes = 0  # accepted writes of Goal Position, single or sync
        self.fault_plan: tuple[int, int] | None = None  # (after this many goal writes, Hardware Error bits)
        self._t = time.monotonic()
        self._put(132, 4, position)

    @property
    def id(self) -> int:
        return self.table[7]

    def _put(self, address: int, size: int, value: int) -> None:
        self.table[address : address + size] = int(value).to_bytes(size, "little", signed=value < 0)

    def get(self, address: int, size: int, signed: bool = False) -> int:
        return int.from_bytes(self.table[address : address + size], "little", signed=signed)

    @property
    def torque(self) -> bool:
        return bool(self.table[64])

    def update(self) -> None:
        """Advance the motion to now."""
        now = time.monotonic()
        dt, self._t = now - self._t, now
        goal = self.get(116, 4, signed=True)
        velocity = 0.0
        if self.torque:
            profile = self.get(112, 4)  # 0.229 rev/min per unit; 0 = unlimited
            speed = min(self.speed, profile * 0.229 * 4096 / 60) if profile else self.speed
            step = speed * dt
            delta = goal - self.position
            self.position = goal if abs(delta) <= step else self.position + step * (1 if delta > 0 else -1)
            velocity = 0.0 if self.position == goal else speed
        self._put(132, 4, int(round(self.position)))
        self._put(128, 4, int(velocity / (0.229 * 4096 / 60)))  # units of 0.229 rpm
        self.table[122] = int(velocity > 0)

    @property
    def hardware_error(self) -> int:
        return self.table[70]

    def error_byte(self, error: int) -> int:
        """A status packet's error byte: the error number plus the alert bit while a hardware error is set."""
        return error | (p.ERRBIT_ALERT if self.table[70] else 0)

    def fault(self, bits: int) -> None:
        """Shut down as the firmware does: set Hardware Error Status, drop torque, hold the position."""
        self.update()
        self.table[70] |= bits
        self.table[64] = 0
        self.fault_time = time.monotonic()

    def reboot(self) -> None:
        """Reboot instruction: hardware error cleared, RAM back to its defaults (torque off, goal = here)."""
        self.update()
        self.table[64] = 0
        self.table[70] = 0
        self._put(108, 4, 0)
        self._put(112, 4, 0)
        self._put(116, 4, int(round(self.position)))
        self.goal_writes = 0
        self.fault_plan = None

    def read(self, address: int, length: int) -> tuple[int, bytes]:
        if length == 0 or address + length > TABLE_SIZE:
            return p.ERR_ACCESS, b""
        self.update()
        return 0, bytes(self.table[address : address + length])

    def write(self, address: int, data: bytes) -> int:
        """Apply a write; returns a Protocol 2.0 error number (0 = done)."""
        self.update()
        span = set(range(address, address + len(data)))
        if not data or not span <= (WRITABLE_RAM | WRITABLE_EEPROM):
            return p.ERR_ACCESS
        if self.torque and any(a < EEPROM_END for a in span):
            return p.ERR_ACCESS
        if address == 116 and len(data) == 4:
            goal = int.from_bytes(data, "little", signed=True)
            if not self.get(52, 4, signed=True) <= goal <= self.get(48, 4, signed=True):
                return p.ERR_DATA_LIMIT
        if address == 64 and data[0] == 1 and self.table[70]:
            return 0  # in shutdown torque cannot come back on (the reply carries the alert bit)
        self.table[address : address + len(data)] = data
        if address == 116:
            self.goal_writes += 1
            if self.fault_plan is not None and self.goal_writes >= self.fault_plan[0]:
                self.fault(self.fault_plan[1])
                self.fault_plan = None
        return 0


class FakeDynamixelBus:
    """Simulated servos behind a pty. Use as a context manager; :attr:`port` is the path to open."""

    def __init__(
        self,
        ids: Iterable[int] = (1, 2, 3, 4),
        speed: float = 20000.0,
        positions: Iterable[int] | None = None,
    ) -> None:
        ids = list(ids)
        positions = list(positions) if positions is not None else [2048] * len(ids)
        self.servos = {i: FakeServo(i, pos, speed) for i, pos in zip(ids, positions, strict=True)}
        self.silent = False
        self.alert_bit = True  # False: a faulted servo's status packets lack bit 7 (only address 70 tells)
        self.corrupt_replies = 0
        self.packets: list[p.Packet] = []
        self.packet_times: list[float] = []
        self._lock = threading.Lock()
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="fake-dynamixel", daemon=True)
        self._thread.start()

    def servo(self, dxl_id: int) -> FakeServo:
        return self.servos[dxl_id]

    def torque(self) -> list[bool]:
        with self._lock:
            return [s.torque for s in self.servos.values()]

    def inject_fault(self, dxl_id: int, bits: int = p.HW_OVERLOAD, after_goal_writes: int = 0) -> None:
        """Shut servo ``dxl_id`` down with Hardware Error ``bits`` once it has accepted ``after_goal_writes``
        more Goal Position writes (0: now)."""
        with self._lock:
            servo = self.servos[dxl_id]
            if after_goal_writes <= 0:
                servo.fault(bits)
            else:
                servo.fault_plan = (servo.goal_writes + after_goal_writes, bits)

    def corrupt_next(self, n: int = 1) -> None:
        """Send the next ``n`` status packets with a wrong CRC."""
        with self._lock:
            self.corrupt_replies = n

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def __enter__(self) -> FakeDynamixelBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- server ----------------------------------------------------------------------------------------------

    def _serve(self) -> None:
        buffer = bytearray()
        while not self._stop.is_set():
            ready, _, _ = select.select([self._master], [], [], 0.005)
            if not ready:
                continue
            try:
                buffer += os.read(self._master, 4096)
            except OSError:
                return
            while True:
                packet, consumed = p.parse(buffer)
                del buffer[:consumed]
                if packet is None:
                    break
                with self._lock:
                    self.packets.append(packet)
                    self.packet_times.append(time.monotonic())
                    reply = b"" if self.silent else self._handle(packet)
                if reply:
                    os.write(self._master, reply)

    def _status(self, dxl_id: int, error: int = 0, params: bytes = b"") -> bytes:
        servo = self.servos.get(dxl_id)
        if servo is not None and self.alert_bit:
            error = servo.error_byte(error)
        raw = p.encode_status(dxl_id, error, params)
        if self.corrupt_replies > 0:
            self.corrupt_replies -= 1
            raw = raw[:-1] + bytes(((raw[-1] + 1) & 0xFF,))
        return raw

    def _handle(self, pkt: p.Packet) -> bytes:
        targets = list(self.servos) if pkt.id == p.BROADCAST_ID else [pkt.id] if pkt.id in self.servos else []
        if not pkt.crc_ok:
            return b"".join(self._status(i, p.ERR_CRC) for i in targets if pkt.id != p.BROADCAST_ID)
        prm = pkt.params
        if pkt.instruction == p.INST_PING:
            return b"".join(
                self._status(i, 0, bytes(self.servos[i].table[0:2]) + bytes((self.servos[i].table[6],)))
                for i in targets  # model number, firmware version
            )
        if pkt.instruction == p.INST_READ and pkt.id in self.servos and len(prm) == 4:
            err, data = self.servos[pkt.id].read(prm[0] | prm[1] << 8, prm[2] | prm[3] << 8)
            return self._status(pkt.id, err, data)
        if pkt.instruction == p.INST_WRITE and pkt.id in self.servos and len(prm) >= 3:
            err = self.servos[pkt.id].write(prm[0] | prm[1] << 8, prm[2:])
            return self._status(pkt.id, err)
        if pkt.instruction == p.INST_REBOOT:
            for i in targets:
                self.servos[i].reboot()
            return b"" if pkt.id == p.BROADCAST_ID else b"".join(self._status(i) for i in targets)
        if pkt.instruction == p.INST_SYNC_READ and pkt.id == p.BROADCAST_ID and len(prm) >= 4:
            address, length = prm[0] | prm[1] << 8, prm[2] | prm[3] << 8
            out = []
            for i in prm[4:]:
                if i in self.servos:
                    err, data = self.servos[i].read(address, length)
                    out.append(self._status(i, err, data))
            return b"".join(out)
        if pkt.instruction == p.INST_SYNC_WRITE and pkt.id == p.BROADCAST_ID and len(prm) >= 4:
            address, length = prm[0] | prm[1] << 8, prm[2] | prm[3] << 8
            block = prm[4:]
            for k in range(0, len(block) - length, length + 1):
                if block[k] in self.servos:
                    self.servos[block[k]].write(address, block[k + 1 : k + 1 + length])
            return b""
        if pkt.id == p.BROADCAST_ID:
            return b""
        return b"".join(self._status(i, p.ERR_INSTRUCTION) for i in targets)
