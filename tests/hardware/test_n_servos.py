"""``hardware.record`` with any number of servos: IDs, limits and speed limits per joint from the config, on the
fake Protocol 2.0 bus (2 and 6 servos, a fault on one of them), bad configs as one line and exit 2, and a
simulated 6-DOF recording that ``data=recorded`` reads with 6 joints."""

import math
from pathlib import Path

import numpy as np
import pytest

from hardware import protocol as p
from hardware.bus import ADDR_PROFILE_ACCELERATION, ADDR_PROFILE_VELOCITY, DynamixelBus, profile_units
from hardware.cli import StoppedError
from hardware.config import ArmConfig
from hardware.fake_bus import FakeDynamixelBus
from hardware.record import main as record_main
from hardware.record import record
from hardware.recording import JOINTS, RecordingWriter, read_recording
from selfmodel.data.recorded import RecordedDataModule
from tests.sim.robots import six_dof_mjcf, two_dof_mjcf

from .conftest import ConstantCamera

TICK = 2 * math.pi / 4096
ARMS = {
    2: {"ids": (7, 3), "limits": ((-0.6, 0.9), (-0.3, 0.5)), "max_velocity": (3.0, 1.5),
        "max_acceleration": (40.0, 20.0)},
    6: {"ids": (1, 2, 3, 4, 5, 6), "limits": tuple((-0.2 - 0.1 * j, 0.3 + 0.1 * j) for j in range(6)),
        "max_velocity": (4.0, 3.0, 2.5, 2.0, 1.5, 1.0), "max_acceleration": 40.0},
}


def arm_config(n: int, port: str, **kw) -> ArmConfig:
    spec = {**ARMS[n], **kw}
    return ArmConfig(port=port, baudrate=1_000_000, retries=2, settle_timeout=1.0, joint_names=tuple(
        f"j{k}" for k in range(n)), offsets=(0,) * n, directions=(1, -1) * (n // 2), rest=(0.0,) * n, **spec)


def _goals_on_the_wire(fake: FakeDynamixelBus, ids: tuple[int, ...], first: int = 0) -> np.ndarray:
    """(K, n) ticks of every Goal Position sync write, in ``ids`` order."""
    rows = []
    for pk in fake.packets[first:]:
        if pk.instruction == p.INST_SYNC_WRITE and pk.params[:2] == bytes((116, 0)):
            block = pk.params[4:]
            got = {block[k]: int.from_bytes(block[k + 1 : k + 5], "little", signed=True)
                   for k in range(0, len(block), 5)}
            rows.append([got[i] for i in ids])
    return np.asarray(rows, dtype=np.float64)


def _writer(path: Path, cfg: ArmConfig) -> RecordingWriter:
    manifest = {"joint_names": list(cfg.joint_names), "resolution": 16, "seed": 2, "source": "dynamixel",
                "arm": cfg.to_dict()}
    return RecordingWriter(path, manifest)


@pytest.mark.parametrize("n", [2, 6])
def test_record_n_servos_within_each_joints_limits_and_speed(tmp_path, n):
    ids = ARMS[n]["ids"]
    with FakeDynamixelBus(ids=ids) as fake:
        cfg = arm_config(n, fake.port)
        bus = DynamixelBus(cfg)
        for j, dxl_id in enumerate(ids):  # each servo's own profile limits, written at connect
            v, a = profile_units(float(cfg.velocity_limits[j]), float(cfg.acceleration_limits[j]))
            assert fake.servo(dxl_id).get(ADDR_PROFILE_VELOCITY, 4) == v
            assert fake.servo(dxl_id).get(ADDR_PROFILE_ACCELERATION, 4) == a
        with _writer(tmp_path / "r", cfg) as w:
            summary = record(bus, ConstantCamera(), w, 5, seed=2, progress=False)
        bus.close()
        ticks = _goals_on_the_wire(fake, ids)
        assert fake.torque() == [False] * n
    assert summary.recorded == 5 and summary.max_error <= cfg.settle_tol
    rec = read_recording(tmp_path / "r")
    assert rec.q.shape == rec.goal.shape == (5, n)
    header = (tmp_path / "r" / JOINTS).read_text().splitlines()[0].split(",")
    assert header == ["index", *(f"q{j}" for j in range(n)), *(f"goal{j}" for j in range(n)), "timestamp"]
    lim = cfg.limits_array
    assert np.all(rec.goal >= lim[:, 0] - 1e-6) and np.all(rec.goal <= lim[:, 1] + 1e-6)
    np.testing.assert_allclose(rec.q, rec.goal, atol=cfg.settle_tol)
    # on the wire: every goal inside its joint's tick range, every joint's steps within its own speed limit
    assert len(ticks) > 20
    for j in range(n):
        lo, hi = cfg.tick_range(j)
        assert ticks[:, j].min() >= lo and ticks[:, j].max() <= hi
    steps = np.abs(np.diff(ticks, axis=0)).max(axis=0)
    allowed = cfg.velocity_limits * cfg.command_period / TICK + 1
    assert np.all(steps <= allowed), (steps, allowed)
    assert np.any(steps > 0.6 * allowed)  # the slowest joint relative to its limit sets the pace: limits bind


def test_fault_on_one_of_six_servos_stops_names_it_and_turns_every_torque_off(tmp_path):
    ids = ARMS[6]["ids"]
    with FakeDynamixelBus(ids=ids) as fake:
        cfg = arm_config(6, fake.port)
        bus = DynamixelBus(cfg)
        fake.inject_fault(5, p.HW_OVERLOAD, after_goal_writes=30)
        with pytest.raises(StoppedError) as info, _writer(tmp_path / "r", cfg) as w:
            record(bus, ConstantCamera(), w, 8, seed=2, progress=False)
        torque = fake.torque()
        bus.close()
    message = str(info.value)
    assert "\n" not in message and "ID 5 (j4) shut down: overload" in message
    assert "hardware.reboot ids=[5]" in message
    assert torque == [False] * 6
    kept = len(read_recording(tmp_path / "r"))
    assert 1 <= kept < 8 and f"({kept} frames kept" in message


def _six(**over) -> list[str]:
    keys = {"ids": "[1,2,3,4,5,6]", "joint_names": "[a,b,c,d,e,f]", "offsets": "[0,0,0,0,0,0]",
            "directions": "[1,1,1,1,1,1]", "limits": "[" + ",".join(["[-1,1]"] * 6) + "]",
            "rest": "[0,0,0,0,0,0]", **over}
    return [f"arm.{k}={v}" for k, v in keys.items()]


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (_six(limits="[[-1,1],[-1,1],[-1,1],[-1,1],[-1,1]]"), "arm.ids has 6 servos [1, 2, 3, 4, 5, 6] but "
                                                              "arm.limits has 5 entries"),
        (["arm.ids=[1,2]"], "arm.ids has 2 servos [1, 2] but arm.joint_names has 4"),
        (_six(ids="[1,2,3,3,5,6]"), "arm.ids = [1, 2, 3, 3, 5, 6]: ID 3 is given more than once"),
        (_six(limits="[[-1,1],[-1,1],[0.5,0.5],[-1,1],[-1,1],[-1,1]]"), "arm.limits[2] (c) = [0.5, 0.5]; need low < "
                                                                        "high"),
        (_six(limits="[[-1,1],[-1,1],[0.8,-0.2],[-1,1],[-1,1],[-1,1]]"), "arm.limits[2] (c) = [0.8, -0.2]"),
        (_six(limits="[[-1,1],[-1,1],[-1],[-1,1],[-1,1],[-1,1]]"), "arm.limits[2] must be [low, high]"),
        (_six(max_velocity="[1,1,1]"), "arm.max_velocity has 3 entries; arm.ids has 6"),
        (_six(max_velocity="[1,1,1,1,50,1]"), "arm.max_velocity[4] = 50 rad/s; allowed: (0, 10]"),
        (_six(), "the project's arm (robot=null) has 4 moving joints"),
        (["record.base_in_mask=maybe"], "record.base_in_mask = 'maybe'; allowed: true, false"),
    ],
)
def test_bad_arm_config_is_one_line_naming_the_key_and_exit_2(tmp_path, capsys, args, expected):
    with pytest.raises(SystemExit) as info:
        record_main([f"out={tmp_path / 'r'}", "frames=2", "--sim", "progress=false", "record.resolution=16", *args])
    assert info.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0], lines
    assert not (tmp_path / "r").exists()  # nothing written, nothing moved


def test_simulated_six_servo_recording_reads_as_six_joints(tmp_path, capsys):
    robot = six_dof_mjcf(tmp_path / "six.xml")
    out = tmp_path / "rec"
    args = [f"out={out}", "frames=6", "--sim", "progress=false", "record.resolution=24", f"robot={robot}",
            *_six(limits="[" + ",".join(["[-1.2,1.2]"] * 6) + "]"), "arm.max_velocity=[3,3,2,2,1,1]"]
    summary = record_main(args)
    assert summary.total == 6 and "6 frames (6 new" in capsys.readouterr().out
    rec = read_recording(out)
    assert rec.q.shape == (6, 6) and rec.manifest["joint_names"] == list("abcdef")
    assert rec.manifest["robot"] == str(robot) and rec.manifest["base_in_mask"] is False
    dm = RecordedDataModule(str(out), resolution=24, progress=False)
    dm.setup()
    assert dm.n_joints == 6 and dm.dataset("train")[0]["q"].shape == (6,)
    assert not dm.static_in_mask
    # a 2-servo arm on the wrong robot file: refused before anything moves
    with pytest.raises(SystemExit):
        record_main([f"out={tmp_path / 'two'}", "frames=2", "--sim", f"robot={two_dof_mjcf(tmp_path / 'two.xml')}",
                     *_six()])
    assert "robot=" in capsys.readouterr().err and not (tmp_path / "two").exists()


def test_preview_of_a_two_servo_arm_draws_its_own_silhouette(tmp_path, capsys):
    from hardware.preview import main as preview_main

    robot = two_dof_mjcf(tmp_path / "two.xml")
    arm = ["arm.ids=[4,9]", "arm.joint_names=[yaw,pitch]", "arm.offsets=[0,0]", "arm.directions=[1,1]",
           "arm.limits=[[-1.2,1.2],[-1.2,1.2]]", "arm.rest=[0,0]"]
    rows = preview_main(["--sim", f"out={tmp_path / 'sheet.png'}", "preview.poses=2", "preview.sim_resolution=96",
                         "record.resolution=48", "preview.points=600", f"robot={robot}", *arm])
    assert len(rows) == 2 and all(len(r.q) == 2 and r.on_mask > 0.9 for r in rows)
    assert "contact sheet of 2 poses" in capsys.readouterr().out


def test_calibrate_and_reboot_reach_every_one_of_six_servos():
    from hardware.calibrate import measure_offsets

    positions = [2048 + 10 * k - 25 for k in range(6)]
    with FakeDynamixelBus(ids=ARMS[6]["ids"], positions=positions) as fake:
        cfg = arm_config(6, fake.port)
        assert measure_offsets(cfg, samples=2) == [pos - 2048 for pos in positions]
        fake.inject_fault(6, p.HW_OVERHEATING)
        with DynamixelBus(cfg, check=False) as bus:
            bus.reboot([6])
            assert bus.hardware_error(6) == 0


def test_sim_variant_is_the_damaged_arm_it_names(tmp_path):
    frames = {}
    for variant in ("intact", "no_end_effector"):
        record_main([f"out={tmp_path / variant}", "frames=1", "--sim", "progress=false", "record.resolution=48",
                     f"sim.variant={variant}"])
        frames[variant] = read_recording(tmp_path / variant).load_frame(0).mean(axis=-1) < 0.35 * 255
    assert frames["intact"].sum() > frames["no_end_effector"].sum() + 5  # the same pose, without its last link
