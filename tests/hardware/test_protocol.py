import random

import dynamixel_sdk
import pytest

from hardware import protocol as p


def test_crc_known_ping_packet():
    # e-manual example: ping ID 1 is FF FF FD 00 01 03 00 01 19 4E
    assert p.crc16(bytes.fromhex("FFFFFD0001030001")) == 0x4E19
    assert p.encode(1, p.INST_PING) == bytes.fromhex("FFFFFD000103000119 4E".replace(" ", ""))


def test_crc_matches_sdk_on_random_data():
    ph = dynamixel_sdk.PacketHandler(2.0)
    rng = random.Random(0)
    for _ in range(200):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64)))
        assert p.crc16(data) == ph.updateCRC(0, list(data), len(data))


@pytest.mark.parametrize(
    "params", [b"\xff\xff\xfd\x01", b"\x00\xff\xff\xfd", b"\xff\xff\xfd\xff\xff\xfd", b"\x01"]
)
def test_stuffing_matches_sdk_and_round_trips(params):
    ph = dynamixel_sdk.PacketHandler(2.0)
    # build the same write packet with the SDK's own stuffing and CRC
    tx = [0] * (len(params) + 10)
    tx[4], tx[5], tx[6], tx[7] = 3, (len(params) + 3) & 0xFF, 0, p.INST_WRITE
    tx[8 : 8 + len(params)] = list(params)
    stuffed = ph.addStuffing(tx)
    total = stuffed[5] + 7
    stuffed[0:4] = [0xFF, 0xFF, 0xFD, 0x00]
    crc = ph.updateCRC(0, stuffed, total - 2)
    stuffed[total - 2], stuffed[total - 1] = crc & 0xFF, crc >> 8
    ours = p.encode(3, p.INST_WRITE, params)
    assert ours == bytes(stuffed[:total])
    packet, consumed = p.parse(bytearray(b"\x00\x13" + ours + b"\xff"))
    assert packet == p.Packet(3, p.INST_WRITE, params, True) and consumed == 2 + len(ours)


def test_parse_waits_for_a_complete_packet_and_flags_bad_crc():
    raw = p.encode(7, p.INST_READ, bytes((132, 0, 4, 0)))
    assert p.parse(bytearray(raw[:-3]))[0] is None
    bad = bytearray(raw)
    bad[-1] ^= 0xFF
    packet, _ = p.parse(bad)
    assert packet is not None and not packet.crc_ok
