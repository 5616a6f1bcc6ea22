"""A fake Dynamixel bus on a pseudo-terminal, for tests that exercise the unmodified ``dynamixel_sdk``.

:class:`FakeDynamixelBus` opens a pty pair and serves simulated XL330-M288 servos on the master side from a
background thread, speaking real Protocol 2.0 (ping, read, write, sync read, sync write, reboot; CRC, byte
stuffing, status packets). ``dynamixel_sdk.PortHandler(fake.port)`` opens the slave path like a real U2D2.
Servos move towards their goal at a finite speed while torque is on, no faster than their Profile Velocity
(address 112) when one is set. Every instruction packet received is kept in :attr:`packets`, with its arrival
time (``time.monotonic()``) in :attr:`packet_times`; every Goal Position a servo accepts is kept in its
:attr:`FakeServo.goal_log` with where the servo was at that moment.

Faults, each as the wire shows it (the packets themselves stay valid Protocol 2.0):

- a shutdown as a real XL330 does it (:meth:`FakeDynamixelBus.inject_fault`: the Hardware Error Status bit is
  set at address 70, torque drops and stays off until a reboot, and every status packet of that servo carries
  the alert bit, bit 7 of its error byte);
- a silent stall (:meth:`~FakeDynamixelBus.stall`: the position stops following the goal, no error bit
  anywhere) and a droop (:attr:`FakeServo.droop`: the servo stops that many ticks short of its goal);
- glitched reads (:meth:`~FakeDynamixelBus.glitch`: a wrong value at an address, e.g. Present Position, in
  the next replies that hold it);
- a dead servo (:meth:`~FakeDynamixelBus.kill`: it neither executes nor answers anything), lost replies
  (:meth:`~FakeDynamixelBus.drop_next`: executed, but the status packet never comes), bad CRCs
  (:meth:`~FakeDynamixelBus.corrupt_next` for the whole bus, :meth:`~FakeDynamixelBus.corrupt` for one servo),
  an error number in the status packet (:meth:`~FakeDynamixelBus.error_next`: the instruction is refused, as
  a servo does), a silent bus (:attr:`~FakeDynamixelBus.silent`); with
  :attr:`~FakeDynamixelBus.sync_read_waits`, the servos after a dead one in a Sync Read stay silent too, as
  servos that wait for the status packet before theirs;
- a vanished port (:meth:`~FakeDynamixelBus.vanish`: the pty's master side closes, as when a U2D2 is
  unplugged; the serial layer then raises ``termios.error`` or ``SerialException``).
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
        self.stall_plan: int | None = None  # stall once this many goal writes were accepted
        self.stalled = False  # the position no longer follows the goal (no error bit: a silent stall)
        self.droop = 0  # ticks short of the goal where the servo stops (a load it cannot overcome)
        self.dead = False  # neither executes nor answers anything
        self.goal_log: list[tuple[float, int, float]] = []  # (time, accepted goal, position then), ticks
        self.glitches: list[list[int]] = []  # [reads to skip, reads to glitch, address, delta] each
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
        if self.torque and not self.stalled:
            profile = self.get(112, 4)  # 0.229 rev/min per unit; 0 = unlimited
            speed = min(self.speed, profile * 0.229 * 4096 / 60) if profile else self.speed
            step = speed * dt
            delta = goal - self.position
            if abs(delta) <= self.droop:
                delta = 0.0
            elif self.droop:
                delta -= self.droop if delta > 0 else -self.droop
            target = self.position + delta
            self.position = target if abs(delta) <= step else self.position + step * (1 if delta > 0 else -1)
            velocity = 0.0 if self.position == target else speed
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
        data = bytearray(self.table[address : address + length])
        for g in self.glitches:
            skip, count, at, delta = g
            if count <= 0 or not address <= at <= address + length - 4:
                continue
            if skip > 0:
                g[0] -= 1
                continue
            g[1] -= 1
            true = int.from_bytes(data[at - address : at - address + 4], "little", signed=True)
            data[at - address : at - address + 4] = (true + delta).to_bytes(4, "little", signed=True)
        self.glitches = [g for g in self.glitches if g[1] > 0]
        return 0, bytes(data)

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
            self.goal_log.append((time.monotonic(), self.get(116, 4, signed=True), self.position))
            if self.fault_plan is not None and self.goal_writes >= self.fault_plan[0]:
                self.fault(self.fault_plan[1])
                self.fault_plan = None
            if self.stall_plan is not None and self.goal_writes >= self.stall_plan:
                self.stalled = True  # where update() at the start of this write left it
                self.stall_time = time.monotonic()
                self.stall_plan = None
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
        self.corrupt_replies = 0  # the next status packets of any servo get a wrong CRC
        self.corrupt_by_id: dict[int, int] = {}  # ID: how many of its next status packets (-1: all)
        self.drop_replies: dict[int | None, int] = {}  # ID (None: any): how many next status packets are lost
        self.errors_by_id: dict[int, list[int]] = {}  # ID: [error number, how many next status packets]
        self.vanished = False
        self.vanish_at: int | None = None  # packet count after which the port disappears
        self.sync_read_waits = False  # True: in a Sync Read, the servos after a silent one stay silent too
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

    def corrupt(self, dxl_id: int, n: int = -1) -> None:
        """Send the next ``n`` status packets of servo ``dxl_id`` with a wrong CRC (-1: every one; 0: stop)."""
        with self._lock:
            self.corrupt_by_id[dxl_id] = n

    def drop_next(self, n: int = 1, dxl_id: int | None = None) -> None:
        """Lose the next ``n`` status packets (of servo ``dxl_id``, or of any servo): the instruction is
        executed, the reply never arrives."""
        with self._lock:
            self.drop_replies[dxl_id] = n

    def error_next(self, dxl_id: int, error: int, n: int = 1) -> None:
        """Servo ``dxl_id`` refuses its next ``n`` instructions that get a reply (-1: all): a status packet
        with error number ``error`` (``hardware.protocol.ERR_*``) and no data, nothing executed."""
        with self._lock:
            self.errors_by_id[dxl_id] = [error, n]

    def glitch(self, dxl_id: int, delta: int, after_reads: int = 0, count: int = 1, address: int = 132) -> None:
        """Add ``delta`` to the 4-byte value at ``address`` (Present Position by default) in ``count`` replies
        of servo ``dxl_id`` that hold it, after ``after_reads`` correct ones: an encoder or bus glitch."""
        with self._lock:
            self.servos[dxl_id].glitches.append([after_reads, count, address, delta])

    def stall(self, dxl_id: int, after_goal_writes: int = 0) -> None:
        """Stop servo ``dxl_id`` following its goal once it has accepted ``after_goal_writes`` more Goal
        Position writes (0: now): torque stays on, no error bit is set, the position stays where it is."""
        with self._lock:
            servo = self.servos[dxl_id]
            if after_goal_writes <= 0:
                servo.update()
                servo.stalled = True
                servo.stall_time = time.monotonic()
            else:
                servo.stall_plan = servo.goal_writes + after_goal_writes

    def kill(self, dxl_id: int) -> None:
        """Servo ``dxl_id`` goes dead (unpowered, a broken cable): no reply to anything, nothing executed."""
        with self._lock:
            self.servos[dxl_id].dead = True

    def vanish(self, after_packets: int = 0) -> None:
        """The port disappears, as when the U2D2 is unplugged: the pty's master side closes, now or once
        ``after_packets`` more instruction packets were served."""
        if after_packets > 0:
            with self._lock:
                self.vanish_at = len(self.packets) + after_packets
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        with self._lock:
            self.vanished = True
        with contextlib.suppress(OSError):
            os.close(self._master)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        fds = (self._slave,) if self.vanished else (self._master, self._slave)
        for fd in fds:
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
                if self.vanish_at is not None and len(self.packets) >= self.vanish_at:
                    with self._lock:
                        self.vanished = True
                    os.close(self._master)
                    return

    @staticmethod
    def _take(counts: dict, key: object) -> bool:
        """Use up one of ``counts[key]`` (-1: never used up); True if there was one."""
        n = counts.get(key, 0)
        if n == 0:
            return False
        if n > 0:
            counts[key] = n - 1
        return True

    def _status(self, dxl_id: int, error: int = 0, params: bytes = b"") -> bytes:
        servo = self.servos.get(dxl_id)
        if servo is not None and self.alert_bit:
            error = servo.error_byte(error)
        raw = p.encode_status(dxl_id, error, params)
        if self._take(self.drop_replies, dxl_id) or self._take(self.drop_replies, None):
            return b""
        if self.corrupt_replies > 0 or self._take(self.corrupt_by_id, dxl_id):
            self.corrupt_replies = max(0, self.corrupt_replies - 1)
            raw = raw[:-1] + bytes(((raw[-1] + 1) & 0xFF,))
        return raw

    def _refusal(self, dxl_id: int) -> int:
        """The error number servo ``dxl_id`` answers its next instruction with instead of executing it (0: none)."""
        pending = self.errors_by_id.get(dxl_id)
        if not pending or pending[1] == 0:
            return 0
        if pending[1] > 0:
            pending[1] -= 1
        return pending[0]

    def _handle(self, pkt: p.Packet) -> bytes:
        alive = [i for i, s in self.servos.items() if not s.dead]
        targets = alive if pkt.id == p.BROADCAST_ID else [pkt.id] if pkt.id in alive else []
        if pkt.id != p.BROADCAST_ID and not targets:
            return b""
        if pkt.id != p.BROADCAST_ID and pkt.crc_ok and pkt.instruction != p.INST_SYNC_READ:
            refused = self._refusal(pkt.id)
            if refused:
                return self._status(pkt.id, refused)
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
                self.servos[i].stalled = False
            return b"" if pkt.id == p.BROADCAST_ID else b"".join(self._status(i) for i in targets)
        if pkt.instruction == p.INST_SYNC_READ and pkt.id == p.BROADCAST_ID and len(prm) >= 4:
            address, length = prm[0] | prm[1] << 8, prm[2] | prm[3] << 8
            out = []
            for i in prm[4:]:
                if i not in targets:
                    if self.sync_read_waits and i in self.servos:
                        break  # each servo answers after the one before it, which never does
                    continue
                refused = self._refusal(i)
                err, data = (refused, b"") if refused else self.servos[i].read(address, length)
                out.append(self._status(i, err, data))
            return b"".join(out)
        if pkt.instruction == p.INST_SYNC_WRITE and pkt.id == p.BROADCAST_ID and len(prm) >= 4:
            address, length = prm[0] | prm[1] << 8, prm[2] | prm[3] << 8
            block = prm[4:]
            for k in range(0, len(block) - length, length + 1):
                if block[k] in targets:
                    self.servos[block[k]].write(address, block[k + 1 : k + 1 + length])
            return b""
        if pkt.id == p.BROADCAST_ID:
            return b""
        return b"".join(self._status(i, p.ERR_INSTRUCTION) for i in targets)
