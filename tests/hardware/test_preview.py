import cv2
import numpy as np
import pytest

from hardware.preview import main as preview_main
from sim.camera import CameraSpec


def test_preview_runs_in_sim_and_writes_its_contact_sheet(tmp_path, capsys):
    out = tmp_path / "sheet.png"
    rows = preview_main(["--sim", f"out={out}", "preview.poses=2", "preview.sim_resolution=96",
                         "record.resolution=48", "preview.points=800"])
    sheet = cv2.imread(str(out))
    assert sheet.shape == (2 * 240, 3 * 240, 3)
    assert len(rows) == 2 and all(r.on_mask > 0.9 for r in rows)  # the silhouette sits on the arm
    np.testing.assert_allclose(rows[0].q, 0.0, atol=0.02)
    assert "contact sheet of 2 poses" in capsys.readouterr().out


def test_preview_errors_are_one_line_exit_2(tmp_path, capsys):
    for argv, expected in (
        ([f"out={tmp_path / 'x.png'}", "arm.port=/dev/ttyNOPE"], "arm.port: serial port /dev/ttyNOPE does not exist"),
        ([f"out={tmp_path / 'x.jpg'}", "--sim"], "the contact sheet is a .png file"),
        ([f"out={tmp_path / 'x.png'}", "--sim", "preview.segmenter=/nope.ckpt"], "/nope.ckpt does not exist"),
    ):
        with pytest.raises(SystemExit) as e:
            preview_main(argv)
        assert e.value.code == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and expected in lines[0], lines


def test_a_wrong_calibration_shows_in_the_on_mask_share():
    from hardware.preview import on_mask_share, silhouette_points
    from sim.arm import ArmSimulator

    simulator = ArmSimulator(resolution=96)
    q = np.array([0.3, 0.6, -0.4, 0.2])
    mask = simulator.render(q).rgb.max(axis=-1) < 0.35 * 255
    good = simulator.camera
    moved = CameraSpec.look_at(target=(0.0, 0.1, 0.0), width=96)  # turned by 5.7 degrees
    assert on_mask_share(silhouette_points(simulator, good, q, 800), mask) > 0.9
    assert on_mask_share(silhouette_points(simulator, moved, q, 800), mask) < 0.6
