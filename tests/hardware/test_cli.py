import pytest

from hardware.calibrate import main as calibrate_main
from hardware.fake_bus import FakeDynamixelBus
from hardware.record import main as record_main


def test_help_prints_the_command_and_its_settings(capsys):
    assert record_main(["--help"]) is None
    out = capsys.readouterr().out
    assert "python -m hardware.record out=DIR frames=N" in out and "max_velocity: 1.5" in out
    record_main(["--cfg", "arm.max_velocity=0.7"])
    assert "max_velocity: 0.7" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--frames", "3"], "unknown option --frames"),
        (["out=x", "frames=3", "source=usb"], "source = 'usb'; allowed: dynamixel, sim"),
        (["out=x", "frames=0", "--sim"], "frames = 0"),
        (["out=x", "frames=3", "arm.limits=[[0,1]]"], "arm.ids has 4 servos [1, 2, 3, 4] but arm.limits has 1 entries"),
        (["out=x", "frames=3", "==bad"], "=="),
    ],
)
def test_user_errors_are_one_line_and_exit_2(argv, expected, capsys):
    with pytest.raises(SystemExit) as e:
        record_main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and expected in err[0], err


def test_calibrate_command_prints_the_offsets(capsys):
    with FakeDynamixelBus(positions=(2148, 2048, 1998, 3072)) as fake:
        offsets = calibrate_main([f"arm.port={fake.port}", "arm.baudrate=1000000", "samples=2"])
    assert offsets == [100, 0, -50, 1024]
    assert "arm.offsets: [100, 0, -50, 1024]" in capsys.readouterr().out
