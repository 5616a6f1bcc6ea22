"""Dynamixel Protocol 2.0 framing: CRC-16, byte stuffing, packet encode/decode.

Used by the fake bus (which must speak the wire format the unmodified ``dynamixel_sdk`` expects); the real
bus leaves framing to the SDK. Packet layout::

    FF FF FD 00 | ID | LEN_L LEN_H | INST | PARAMS... | CRC_L CRC_H

LEN counts INST + PARAMS + CRC after stuffing. Stuffing inserts an extra FD after every FF FF FD that
occurs inside INST/PARAMS so a payload never looks like a header. The CRC covers everything before it.
"""

from __future__ import annotations

from dataclasses import dataclass

HEADER = bytes((0xFF, 0xFF, 0xFD, 0x00))
BROADCAST_ID = 0xFE

INST_PING = 0x01
INST_READ = 0x02
INST_WRITE = 0x03
INST_REBOOT = 0x08
INST_STATUS = 0x55
INST_SYNC_READ = 0x82
INST_SYNC_WRITE = 0x83

# status error numbers (low 7 bits of the error byte)
ERR_RESULT_FAIL = 1
ERR_INSTRUCTION = 2
ERR_CRC = 3
ERR_DATA_RANGE = 4
ERR_DATA_LENGTH = 5
ERR_DATA_LIMIT = 6
ERR_ACCESS = 7
# bit 7 of the error byte: the servo has a hardware error (read Hardware Error Status, address 70)
ERRBIT_ALERT = 0x80

# Hardware Error Status bits (XL330 control table, address 70) and what each means for the user
HW_INPUT_VOLTAGE = 0x01
HW_OVERHEATING = 0x04
HW_ENCODER = 0x08
HW_ELECTRICAL_SHOCK = 0x10
HW_OVERLOAD = 0x20
HARDWARE_ERRORS = {
    HW_INPUT_VOLTAGE: "input voltage error (supply outside 3.7-6 V)",
    HW_OVERHEATING: "overheating",
    HW_ENCODER: "motor encoder error",
    HW_ELECTRICAL_SHOCK: "electrical shock (short circuit or power surge)",
    HW_OVERLOAD: "overload (the load exceeded the servo's torque)",
}


def describe_hardware_error(status: int) -> str:
    """The faults set in a Hardware Error Status byte, e.g. ``"overload (...)"``; ``"unknown bits 0x02"``."""
    names = [text for bit, text in HARDWARE_ERRORS.items() if status & bit]
    rest = status & ~sum(HARDWARE_ERRORS)
    if rest:
        names.append(f"unknown bits 0x{rest:02x}")
    return " and ".join(names) if names else "no hardware error"


def _crc_table(poly: int = 0x8005) -> list[int]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ poly) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray) -> int:
    """Dynamixel CRC-16 (polynomial 0x8005, initial value 0, not reflected) of ``data``."""
    crc = 0
    for byte in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
    return crc


def stuff(payload: bytes) -> bytes:
    """Insert FD after each FF FF FD in ``payload`` (INST + PARAMS)."""
    out = bytearray()
    for byte in payload:
        out.append(byte)
        if byte == 0xFD and len(out) >= 3 and out[-2] == 0xFF and out[-3] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(payload: bytes) -> bytes:
    """Undo :func:`stuff`: drop the FD that follows each FF FF FD."""
    out = bytearray()
    i = 0
    while i < len(payload):
        out.append(payload[i])
        if (
            payload[i] == 0xFD
            and len(out) >= 3
            and out[-2] == 0xFF
            and out[-3] == 0xFF
            and i + 1 < len(payload)
            and payload[i + 1] == 0xFD
        ):
            i += 1
        i += 1
    return bytes(out)


def encode(dxl_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A complete packet: header, ID, length, instruction, stuffed params, CRC."""
    body = stuff(bytes((instruction,)) + bytes(params))
    length = len(body) + 2
    head = HEADER + bytes((dxl_id, length & 0xFF, length >> 8))
    packet = head + body
    crc = crc16(packet)
    return packet + bytes((crc & 0xFF, crc >> 8))


def encode_status(dxl_id: int, error: int = 0, params: bytes = b"") -> bytes:
    """A status packet (instruction 0x55): error byte then the returned data."""
    return encode(dxl_id, INST_STATUS, bytes((error,)) + bytes(params))


@dataclass(frozen=True)
class Packet:
    id: int
    instruction: int
    params: bytes
    crc_ok: bool


def parse(buffer: bytearray) -> tuple[Packet | None, int]:
    """Find the first complete packet in ``buffer``.

    Returns ``(packet, consumed)``: ``packet`` is None when no complete packet is there yet; ``consumed`` is
    how many leading bytes the caller may drop (garbage before a header, plus the packet itself if found).
    """
    start = buffer.find(HEADER)
    if start < 0:
        # keep a possible partial header at the end
        return None, max(0, len(buffer) - 3)
    if len(buffer) < start + 7:
        return None, start
    length = buffer[start + 5] | (buffer[start + 6] << 8)
    end = start + 7 + length
    if length < 3:
        return None, start + 4
    if len(buffer) < end:
        return None, start
    raw = bytes(buffer[start:end])
    crc_ok = crc16(raw[:-2]) == (raw[-2] | (raw[-1] << 8))
    body = unstuff(raw[7:-2])
    return Packet(raw[4], body[0], body[1:], crc_ok), end
