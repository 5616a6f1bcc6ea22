"""The fake bus's fault injections, seen through the unmodified ``dynamixel_sdk``: each one is what a real bus
shows on the wire (valid Protocol 2.0 packets, or none), so the bus tests exercise the SDK's own handling."""

import termios

import dynamixel_sdk as sdk
import pytest
import serial

from hardware import protocol as p
from hardware.fake_bus import FakeDynamixelBus


@pytest.fixture
def link():
    with FakeDynamixelBus(ids=(1, 2, 3)) as fake:
        port = sdk.PortHandler(fake.port)
        assert port.openPort() and port.setBaudRate(1_000_000)
        yield fake, port, sdk.PacketHandler(2.0)
        port.closePort()


def _sync_read(port, ph, ids=(1, 2, 3)) -> dict[int, tuple[int, int]]:
    """{ID: (Present Position, error byte)} of the status packets that came back."""
    assert ph.syncReadTx(port, 132, 4, list(ids), len(ids), False) == sdk.COMM_SUCCESS
    out = {}
    while True:
        rx, result = ph.rxPacket(port, False)
        if result != sdk.COMM_SUCCESS:
            return out
        out[rx[4]] = (int.from_bytes(bytes(rx[9:13]), "little", signed=True) if len(rx) >= 15 else None, rx[8])


def test_glitch_changes_only_the_chosen_replies_of_one_servo(link):
    fake, port, ph = link
    fake.glitch(2, delta=1304, after_reads=1, count=2)
    assert _sync_read(port, ph) == {1: (2048, 0), 2: (2048, 0), 3: (2048, 0)}
    assert _sync_read(port, ph)[2] == (3352, 0)
    assert ph.read4ByteTxRx(port, 2, 132)[0] == 3352  # a single read holds the glitched address too
    assert ph.read4ByteTxRx(port, 2, 132)[0] == 2048
    assert fake.servo(2).get(132, 4) == 2048  # the control table itself is right


def test_dead_servo_answers_nothing_and_executes_nothing(link):
    fake, port, ph = link
    fake.kill(2)
    assert ph.ping(port, 2)[1] == sdk.COMM_RX_TIMEOUT
    assert ph.write1ByteTxRx(port, 2, 64, 1)[0] == sdk.COMM_RX_TIMEOUT
    assert not fake.servo(2).torque
    assert set(_sync_read(port, ph)) == {1, 3}


def test_lost_replies_are_executed_but_never_answered(link):
    fake, port, ph = link
    fake.drop_next(2, dxl_id=3)
    assert ph.write1ByteTxRx(port, 3, 64, 1)[0] == sdk.COMM_RX_TIMEOUT
    assert fake.servo(3).torque
    assert set(_sync_read(port, ph)) == {1, 2}
    assert set(_sync_read(port, ph)) == {1, 2, 3}


def test_bad_crc_of_one_servo_every_time(link):
    fake, port, ph = link
    fake.corrupt(1)
    for _ in range(3):
        assert ph.ping(port, 1)[1] == sdk.COMM_RX_CORRUPT
    assert ph.ping(port, 2)[1] == sdk.COMM_SUCCESS
    fake.corrupt(1, 0)
    assert ph.ping(port, 1)[1] == sdk.COMM_SUCCESS


def test_error_number_refuses_the_instruction(link):
    fake, port, ph = link
    fake.error_next(2, p.ERR_DATA_RANGE, n=1)
    result, error = ph.write1ByteTxRx(port, 2, 64, 1)
    assert result == sdk.COMM_SUCCESS and error == p.ERR_DATA_RANGE and not fake.servo(2).torque
    fake.error_next(3, p.ERR_INSTRUCTION, n=-1)
    assert _sync_read(port, ph)[3] == (None, p.ERR_INSTRUCTION)
    assert _sync_read(port, ph)[3] == (None, p.ERR_INSTRUCTION)
    assert ph.write1ByteTxRx(port, 2, 64, 1) == (sdk.COMM_SUCCESS, 0) and fake.servo(2).torque


def test_stall_and_droop_are_silent(link):
    fake, port, ph = link
    for i in (1, 2):
        ph.write1ByteTxRx(port, i, 64, 1)
    fake.stall(1, after_goal_writes=1)
    fake.servo(2).droop = 60
    for i in (1, 2):
        ph.write4ByteTxRx(port, i, 116, 3000)
    fake.servo(2).speed = 1e9
    for i in (1, 2):
        fake.servo(i).update()
    assert fake.servo(1).position == 2048 and fake.servo(1).torque and fake.servo(1).hardware_error == 0
    assert fake.servo(2).position == 3000 - 60
    assert [g for _, g, _ in fake.servo(1).goal_log] == [3000]


def test_vanished_port_raises_termios_error_in_the_serial_layer(link):
    fake, port, ph = link
    fake.vanish()
    with pytest.raises((termios.error, serial.SerialException, OSError)):
        ph.ping(port, 1)
