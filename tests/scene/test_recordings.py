"""Scene recordings: one scene held while the arm moves; the plate of a recording; recordings in labelled folders."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from selfmodel.background.plate import background_plate, recording_plates
from selfmodel.background.recording import RecordingDrift, plan_recording, recording_ids
from selfmodel.background.scene import SceneBackground
from selfmodel.corrupt.sensor import SensorParams
from selfmodel.data.cache import RenderSet
from selfmodel.data.labelled import LabelledDataModule, read_labelled, write_labelled
from selfmodel.data.sim import SimDataModule
from sim.scene import SceneSpec
from sim.scene.spec import Clutter, Light

SMALL = {"width": 80, "height": 64, "texture_size": 16, "textures_per_family": 1, "shadow_size": 256, "workers": 1}
STILL = {"scene": {"shadows": False, "clutter_front": [0, 0]}, "sensor": {"enabled": ["gamma", "white_balance"]},
         "recording_drift": {"exposure_ev": 0.0, "white_balance": 0.0}}


def _dm(tmp_path, background, n=8, resolution=32) -> SimDataModule:
    dm = SimDataModule(resolution=resolution, n_train=n, n_val=2, n_test=2, seed=0, cache_dir=str(tmp_path),
                       background=background, progress=False)
    dm.setup()
    return dm


def _outside_the_arm(r: RenderSet, a: int, b: int) -> np.ndarray:
    """Pixels that show neither frame's arm, nor a pixel next to it (the area-downsampled edge)."""
    arm = torch.from_numpy(r.body()[[a, b]] | r.geometry_mask[[a, b]]).float()[:, None]
    near = F.max_pool2d(arm, 5, stride=1, padding=2)[:, 0].amax(0) > 0
    return ~near.numpy()


def test_a_recordings_frames_share_one_scene_and_differ_only_by_the_arm(tmp_path):
    bg = SceneBackground(families="random", recording_frames=4, **SMALL, **STILL)
    r = _dm(tmp_path, bg).renders["train"]
    assert r.recording.tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
    for a, b in ((0, 1), (1, 3), (4, 7)):
        out = _outside_the_arm(r, a, b)
        assert out.mean() > 0.5
        assert np.array_equal(r.rgb[a][out], r.rgb[b][out]), (a, b)
    out = _outside_the_arm(r, 0, 4)
    assert (r.rgb[0][out] != r.rgb[4][out]).any(axis=-1).mean() > 0.3  # another recording: another room
    # with the camera model on, the same room differs by the sensor's noise, not by the scene
    noisy = _dm(tmp_path / "n", SceneBackground(families="random", recording_frames=4, **SMALL,
                                                 scene=STILL["scene"])).renders["train"]
    out = _outside_the_arm(noisy, 0, 1)
    diff = np.abs(noisy.rgb[0][out].astype(int) - noisy.rgb[1][out].astype(int))
    assert 0 < diff.mean() < 20


def test_recording_ids_survive_the_render_cache(tmp_path):
    bg = SceneBackground(families="random", recording_frames=3, **SMALL, **STILL)
    first = _dm(tmp_path, bg).renders["train"]
    again = _dm(tmp_path, SceneBackground(families="random", recording_frames=3, **SMALL, **STILL))
    assert np.array_equal(again.renders["train"].recording, first.recording)
    assert again.recordings("train").tolist() == recording_ids(8, 3).tolist() == [0, 0, 0, 1, 1, 1, 2, 2]


def test_a_recording_plan_moves_its_distractor_and_switches_its_lights():
    spec = SceneSpec(clutter=[Clutter("box", np.zeros(3), np.array([1.0, 0, 0, 0]), np.full(3, 0.02),
                                      np.ones(4), 0.0, False, False)],
                     lights=[Light(np.ones(3), -np.ones(3), np.ones(3), 0.0, False)], ambient=0.2)
    rng = np.random.default_rng(0)
    plan = plan_recording(rng, spec, SensorParams(exposure_ev=0.5), 10, RecordingDrift(0.4, 0.1),
                          distractor=True, light_change=True)
    first, last = plan.spec_at(0), plan.spec_at(9)
    assert np.linalg.norm(first.clutter[0].pos - last.clutter[0].pos) > 0.2
    at, factor = plan.light_change
    before, after = plan.spec_at(at - 1), plan.spec_at(at)
    assert np.allclose(before.lights[0].rgb, 1.0) and np.allclose(after.lights[0].rgb, factor)
    evs = [plan.sensor_at(k, SensorParams()).exposure_ev for k in range(10)]
    assert max(evs) - min(evs) <= 0.4 + 1e-9 and max(evs) - min(evs) > 0.05  # a slow drift of at most 0.4 stops
    with pytest.raises(ValueError, match="recording_drift.exposure_ev must be in"):
        RecordingDrift(exposure_ev=-1)
    with pytest.raises(ValueError, match="background.recording_frames must be an integer >= 0"):
        SceneBackground(recording_frames=-2)


def test_the_plate_is_the_room_without_what_passes_through():
    rng = torch.Generator().manual_seed(0)
    room = torch.rand(1, 3, 12, 12, generator=rng)
    frames = room.repeat(9, 1, 1, 1)
    arm = torch.zeros(9, 1, 12, 12, dtype=torch.bool)
    for k in range(9):  # an "arm" that moves one column per frame
        arm[k, :, :, k] = True
        frames[k, :, :, k] = 0.0
    plate, support = background_plate(frames, window=8, stride=1)
    assert torch.allclose(plate, (room * 255).round().repeat(9, 1, 1, 1) / 255)  # a minority everywhere
    assert float(support.min()) == 1.0
    # a pixel the arm holds in most frames: the plain median keeps the arm, leaving it out finds the room
    frames[:6, :, 0, 0] = 0.0
    arm[:6, :, 0, 0] = True
    plain, _ = background_plate(frames, window=8, stride=1)
    clean, support = background_plate(frames, arm, window=8, stride=1)
    assert float(plain[8, 0, 0, 0]) == 0.0
    assert abs(float(clean[8, 0, 0, 0]) - float(room[0, 0, 0, 0])) < 1 / 255
    assert float(support[8, 0, 0, 0]) == pytest.approx(3 / 8)
    # every frame excluded: the plain median and support 0
    everywhere = torch.ones(9, 1, 12, 12, dtype=torch.bool)
    _, none = background_plate(frames, everywhere, window=4)
    assert float(none.max()) == 0.0
    with pytest.raises(ValueError, match="at least 2 frames"):
        background_plate(frames[:1])
    with pytest.raises(ValueError, match="window must be an integer >= 1"):
        background_plate(frames, window=0)
    # recordings are kept apart: each recording's plate from its own frames only
    two = torch.cat([frames[:4], torch.ones(4, 3, 12, 12)])
    p, s = recording_plates(two, torch.tensor([0, 0, 0, 0, 1, 1, 1, 1]), window=3)
    assert float(p[4:].min()) == 1.0 and float(s.min()) == 1.0


def _folder(tmp_path, n=6, recordings=None):
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (n, 16, 16, 3), dtype=np.uint8)
    masks = rng.uniform(size=(n, 16, 16)) > 0.8
    q = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
    return write_labelled(tmp_path / "set", frames, masks, q, None, recordings)


def test_recordings_csv_is_read_checked_and_split(tmp_path):
    path = _folder(tmp_path, recordings=["a", "a", "a", "b", "b", "b"])
    assert read_labelled(path).recordings.tolist() == [0, 0, 0, 1, 1, 1]
    dm = LabelledDataModule(str(path), resolution=16, progress=False)
    assert dm.recordings("test").tolist() == [0, 0, 0, 1, 1, 1]
    split = LabelledDataModule(str(path), resolution=16, progress=False, fractions=(0.5, 0.17, 0.33))
    split.setup()
    assert sum(split.counts.values()) == 6 and split.counts["train"] >= 2
    assert len(split.recordings("train")) == split.counts["train"]
    csv = path / "recordings.csv"
    csv.write_text("index,recording\n0,a\n1,a\n2,a\n3,b\n4,b\n")
    with pytest.raises(ValueError, match=r"recordings.csv: frame 5 \(listed in joints.csv\) has no recording"):
        read_labelled(path)
    csv.write_text("index,recording\n0,a\n1,a\n2,a\n3,b\n4,b\n5,b\n9,c\n")
    with pytest.raises(ValueError, match=r"recordings.csv: index 9 has no row in .*joints.csv"):
        read_labelled(path)
    csv.write_text("index,recording\n0,a\n0,a\n1,a\n2,a\n3,b\n4,b\n5,b\n")
    with pytest.raises(ValueError, match=r"recordings.csv line 3: index 0 is listed twice"):
        read_labelled(path)
    csv.write_text("index,take\n0,a\n")
    with pytest.raises(ValueError, match=r"recordings.csv: the header must be index,recording"):
        read_labelled(path)
    held_out = LabelledDataModule(str(_folder(tmp_path / "x")), resolution=16, progress=False)
    with pytest.raises(ValueError, match="has no train frames"):
        held_out.dataset("train")


def test_a_shared_scene_holds_every_split_in_one_room(tmp_path):
    kw = dict(families="random", recording_frames=100, **SMALL, **STILL)
    shared = _dm(tmp_path / "s", SceneBackground(shared_scene=True, **kw)).renders
    apart = _dm(tmp_path / "a", SceneBackground(**kw)).renders
    for renders, same in ((shared, True), (apart, False)):
        both = RenderSet(q=np.concatenate([renders["train"].q[:1], renders["test"].q[:1]]),
                         rgb=np.concatenate([renders["train"].rgb[:1], renders["test"].rgb[:1]]),
                         robot_mask=np.concatenate([renders["train"].robot_mask[:1], renders["test"].robot_mask[:1]]),
                         geometry_mask=np.concatenate([renders["train"].geometry_mask[:1],
                                                       renders["test"].geometry_mask[:1]]),
                         ee=np.zeros((2, 3), np.float32),
                         body_mask=np.concatenate([renders["train"].body()[:1], renders["test"].body()[:1]]))
        out = _outside_the_arm(both, 0, 1)
        assert np.array_equal(both.rgb[0][out], both.rgb[1][out]) == same
