import json
import shutil

import numpy as np
import pytest

from hardware.recording import JOINTS, MANIFEST, RecordingWriter, frame_name, read_recording

MANIFEST_BASE = {"joint_names": ["a", "b", "c", "d"], "resolution": 8, "seed": 0, "source": "test",
                 "arm": {"limits": [[-1.6, 1.6]] * 4}}


def _write(path, n):
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (n, 8, 8, 3), dtype=np.uint8)
    with RecordingWriter(path, MANIFEST_BASE) as w:
        for i in range(n):
            w.append(np.full(4, 0.1 * i), np.full(4, 0.1 * i + 0.01), frames[i], 1000.0 + i)
    return frames


def test_round_trip(tmp_path):
    frames = _write(tmp_path / "r", 5)
    rec = read_recording(tmp_path / "r")
    assert len(rec) == 5 and rec.q.shape == (5, 4) and rec.q.dtype == np.float32
    np.testing.assert_allclose(rec.q[:, 0], 0.1 * np.arange(5), atol=1e-7)
    np.testing.assert_allclose(rec.goal[:, 3], 0.1 * np.arange(5) + 0.01, atol=1e-7)
    np.testing.assert_array_equal(rec.timestamp, 1000.0 + np.arange(5))
    np.testing.assert_array_equal(rec.load_frames(), frames)  # PNG is lossless
    assert rec.manifest["format"] == "selfmodel-recording" and len(rec.manifest["sessions"]) == 1


def test_truncated_last_line_is_reported_then_repaired_on_resume(tmp_path):
    path = tmp_path / "r"
    _write(path, 4)
    with open(path / JOINTS, "a") as f:
        f.write("4,0.1,0.2")  # the recorder died while appending row 4
    with pytest.raises(ValueError, match=r"joints\.csv line 6 is truncated"):
        read_recording(path)
    (path / "frames" / ".000004.png.abc.tmp").write_bytes(b"partial")
    with RecordingWriter(path, MANIFEST_BASE) as w:
        assert len(w) == 4
        w.append(np.zeros(4), np.zeros(4), np.zeros((8, 8, 3), np.uint8), 2000.0)
    rec = read_recording(path)
    assert len(rec) == 5 and rec.timestamp[-1] == 2000.0
    assert not list((path / "frames").glob(".*.tmp"))
    assert [s["start_index"] for s in rec.manifest["sessions"]] == [0, 4]


def test_missing_image_names_the_file(tmp_path):
    _write(tmp_path / "r", 3)
    (tmp_path / "r" / "frames" / frame_name(1)).unlink()
    with pytest.raises(FileNotFoundError, match=r"frames/000001\.png"):
        read_recording(tmp_path / "r")


def test_corrupt_png_names_the_file(tmp_path):
    _write(tmp_path / "r", 3)
    png = tmp_path / "r" / "frames" / frame_name(2)
    png.write_bytes(png.read_bytes()[:40])
    rec = read_recording(tmp_path / "r")
    with pytest.raises(ValueError, match=r"corrupt image .*frames/000002\.png"):
        rec.load_frames()


def test_wrong_joint_count_names_the_file(tmp_path):
    _write(tmp_path / "r", 2)
    manifest = json.loads((tmp_path / "r" / MANIFEST).read_text())
    manifest["joint_names"] = ["a", "b", "c"]
    (tmp_path / "r" / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=r"joints\.csv header has 4 joint columns.*manifest\.json says 3"):
        read_recording(tmp_path / "r")


def test_bad_rows_and_manifest(tmp_path):
    path = tmp_path / "r"
    _write(path, 3)
    good = (path / JOINTS).read_text()
    (path / JOINTS).write_text(good.replace("\n1,", "\n7,", 1))
    with pytest.raises(ValueError, match=r"line 3 has index 7 .* expected index 1"):
        read_recording(path)
    (path / JOINTS).write_text(good.replace("\n1,", "\n1,x,", 1))
    with pytest.raises(ValueError, match="line 3 has 11 fields"):
        read_recording(path)
    (path / MANIFEST).write_text("{not json")
    with pytest.raises(ValueError, match=r"manifest\.json is not valid JSON"):
        read_recording(path)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        read_recording(tmp_path / "nowhere")


def test_resume_refuses_other_settings_and_foreign_folders(tmp_path):
    _write(tmp_path / "r", 2)
    with pytest.raises(ValueError, match="seed is 3 now but 0"):
        RecordingWriter(tmp_path / "r", {**MANIFEST_BASE, "seed": 3})
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("hi")
    with pytest.raises(ValueError, match="not a recording"):
        RecordingWriter(tmp_path / "other", MANIFEST_BASE)
    shutil.rmtree(tmp_path / "other")
    writer = RecordingWriter(tmp_path / "r", MANIFEST_BASE)
    with writer as w, pytest.raises(ValueError, match="frame must be"):
        w.append(np.zeros(4), np.zeros(4), np.zeros((9, 8, 3), np.uint8), 0.0)


def test_writer_refuses_a_row_the_reader_would_refuse(tmp_path):
    path = tmp_path / "r"
    _write(path, 2)
    frame = np.zeros((8, 8, 3), np.uint8)
    with RecordingWriter(path, MANIFEST_BASE) as w:
        with pytest.raises(ValueError, match=r"measured angle of joint 0 \(a\) = 3\.2400 rad is outside arm\.limits"):
            w.append(np.array([3.24, 0.0, 0.0, 0.0]), np.zeros(4), frame, 5000.0)
        with pytest.raises(ValueError, match=r"commanded angle of joint 3 \(d\)"):
            w.append(np.zeros(4), np.array([0.0, 0.0, 0.0, -1.7]), frame, 5000.0)
        assert len(w) == 2
    assert len(read_recording(path)) == 2 and not (path / "frames" / frame_name(2)).exists()
