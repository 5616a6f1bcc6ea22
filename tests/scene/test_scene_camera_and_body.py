"""A self-model's scenes: one camera for a whole recording (camera_jitter=fixed), and the links' whole
silhouette (the body mask) kept beside their visible pixels."""

from __future__ import annotations

import math

import joblib
import numpy as np
import pytest
import torch

from selfmodel.background.composited import ProceduralBackground
from selfmodel.background.scene import CAMERA_JITTER, SceneBackground
from selfmodel.background.scene_worker import SceneWorker
from selfmodel.base.builders import build_datamodule
from selfmodel.config.schema import RULES
from selfmodel.data.cache import CacheInvalidError, RenderSet, _read, check_renders
from selfmodel.data.sim import SimDataModule
from selfmodel.ffksm.build import build_ffksm
from selfmodel.ffksm.evaluate import evaluate_ffksm
from selfmodel.metrics.mask import mask_mse
from selfmodel.tasks.damage import ground_truth_errors
from sim.arm import ArmSimulator
from sim.scene import SceneRanges, sample_camera
from tests.helpers import TINY, compose_config

SMALL = {"width": 64, "height": 64, "texture_size": 16, "textures_per_family": 1, "shadow_size": 256, "workers": 1}
# Nothing but the jittered camera: the mask then depends on the pose and the camera alone.
CAMERA_ONLY = {"backdrops": [0, 0], "table": False, "clutter_behind": [0, 0], "clutter_front": [0, 0],
               "lights": [0, 0], "arm_colours": [], "camera_shift_m": 0.01, "camera_rotation_deg": 1.0,
               "fov_jitter_deg": 1.0}


@pytest.fixture(scope="module")
def sim64():
    sim = ArmSimulator(resolution=64)
    yield sim
    sim.close()


def _masks(bg: SceneBackground, sim, q: np.ndarray, split: str, seed: int = 0) -> list[np.ndarray]:
    worker = SceneWorker(bg, sim)
    try:
        return [worker.frame(i, q, split, seed)[1] for i in range(len(q))]
    finally:
        worker.close()


def test_none_is_the_configured_camera_in_every_frame(sim64):
    q = sim64.sample_valid_poses(3, 6)
    bg = SceneBackground(families="random", scene=CAMERA_ONLY, sensor={"enabled": []}, camera_jitter="none",
                         **SMALL)
    for i, m in enumerate(_masks(bg, sim64, q, "train")):
        assert np.array_equal(m, sim64.render(q[i]).robot_mask)  # jitter ranges set, camera unmoved


def test_a_fixed_camera_is_the_same_for_every_frame_and_split(sim64):
    q1 = sim64.sample_valid_poses(1, 5)
    q = np.repeat(q1, 3, axis=0)  # one pose, three frames
    fixed = SceneBackground(families="random", scene=CAMERA_ONLY, sensor={"enabled": []}, camera_jitter="fixed",
                            **SMALL)
    per_frame = SceneBackground(families="random", scene=CAMERA_ONLY, sensor={"enabled": []}, **SMALL)
    train, test = _masks(fixed, sim64, q, "train"), _masks(fixed, sim64, q, "test")
    for m in (*train, *test):
        assert np.array_equal(m, train[0])  # one camera for the whole recording
    moving = _masks(per_frame, sim64, q, "train")
    assert not all(np.array_equal(m, moving[0]) for m in moving)  # every frame its own camera
    # The fixed camera is a jittered one (not the configured pose), drawn from the seed.
    white = sim64.render(q1[0]).robot_mask
    assert not np.array_equal(train[0], white)
    other_seed = _masks(fixed, sim64, q[:1], "train", seed=1)[0]
    assert not np.array_equal(other_seed, train[0])
    other_scenes = SceneBackground(families="random", scene=CAMERA_ONLY, sensor={"enabled": []},
                                   camera_jitter="fixed", seed_offset=5, **SMALL)
    assert np.array_equal(_masks(other_scenes, sim64, q[:1], "test")[0], train[0])  # same room, same camera
    shift, rotvec, fov = fixed.recording_camera(0)
    assert np.array_equal(shift, fixed.recording_camera(0)[0]) and per_frame.recording_camera(0) is None
    assert np.abs(shift).max() > 0 and np.abs(rotvec).max() > 0 and fov != 0


def test_camera_jitter_is_the_models_choice_and_a_bad_value_names_the_key(tmp_path):
    assert compose_config(tmp_path, tmp_path, ["background=scene"]).background.camera_jitter == "none"
    seg = compose_config(tmp_path, tmp_path, ["model=segmenter", "background=scene"])
    assert seg.background.camera_jitter == "per_frame"
    with pytest.raises(ValueError, match="background.camera_jitter"):
        SceneBackground(camera_jitter="sometimes")
    rule = RULES["model.scene_camera"]  # the config check allows what the background takes, nothing else
    assert all(rule.ok(v) for v in CAMERA_JITTER) and not rule.ok("sometimes")
    with pytest.raises(ValueError, match="background.camera_jitter=fixed cannot go with background.composite"):
        SceneBackground(camera_jitter="fixed", composite_share=0.5, composite=ProceduralBackground("blobs"))


def test_the_body_mask_is_the_arm_alone_and_the_visible_mask_what_is_not_covered(tmp_path):
    """With objects in front, the visible mask loses what they cover; the body mask is the white-wall mask
    (camera jitter off: the same camera), in the cache too."""
    bg = SceneBackground(families="occluded", scene={"camera_shift_m": 0.0, "camera_rotation_deg": 0.0,
                                                     "fov_jitter_deg": 0.0}, **SMALL)
    dm = SimDataModule(resolution=64, n_train=6, n_val=2, n_test=2, seed=0, cache_dir=str(tmp_path),
                       background=bg, progress=False)
    dm.setup()
    white = SimDataModule(resolution=64, n_train=6, n_val=2, n_test=2, seed=0, cache_dir=str(tmp_path / "w"),
                          progress=False)
    white.setup()
    r, w = dm.renders["train"], white.renders["train"]
    assert r.body_mask is not None and white.renders["train"].body_mask is None
    assert np.array_equal(r.body_mask, w.robot_mask)
    assert not (r.robot_mask & ~r.body_mask).any()  # visible pixels are body pixels
    assert (r.body_mask.sum((1, 2)) > r.robot_mask.sum((1, 2))).mean() >= 0.5  # the occluded family covers
    q, body, _ = dm.split_truth("train", mask="body")
    assert torch.equal(body[:, 0].bool(), torch.from_numpy(r.body_mask))
    assert torch.equal(dm.split_truth("train")[1][:, 0].bool(), torch.from_numpy(r.robot_mask))
    assert dm.has_occlusion("test") and not white.has_occlusion("test")
    with pytest.raises(ValueError, match="'visible' or 'body'"):
        dm.split_truth("train", mask="full")
    # The cached files hold the body masks; their digests cover them.
    loaded = [_read(path) for path in tmp_path.glob("renders-*.npz")]
    assert len(loaded) == 3
    for part in ("train", "val", "test"):
        r = dm.renders[part]
        match = [f for f, _, _ in loaded if f.body_mask.shape == r.body_mask.shape and np.array_equal(f.q, r.q)]
        assert len(match) == 1 and np.array_equal(match[0].body_mask, r.body_mask)
    loaded, _, digest = loaded[0]
    assert digest == loaded.digest()
    changed = RenderSet(loaded.q, loaded.rgb, loaded.robot_mask, loaded.geometry_mask, loaded.ee,
                        body_mask=~loaded.body_mask)
    assert changed.digest() != loaded.digest()
    plain = RenderSet(w.q, w.rgb, w.robot_mask, w.geometry_mask, w.ee)
    assert np.array_equal(plain.body(), w.robot_mask)


def test_the_self_model_is_scored_against_the_body_and_beside_it_the_visible_pixels(tmp_path):

    small = [f"background.{k}={v}" for k, v in SMALL.items()]
    cfg = compose_config(tmp_path, tmp_path / "cache", [*TINY, "background=scene", "background.families=occluded",
                                                        *small, "model.evaluation.n_3d_poses=0"])
    dm = build_datamodule(cfg)
    dm.setup()
    module = build_ffksm(cfg, dm)
    metrics = evaluate_ffksm(module, dm, tmp_path, cfg)
    q, body, _ = dm.split_truth("test", mask="body")
    visible = dm.split_truth("test")[1]
    assert not torch.equal(body, visible)
    pred = module.render_images(q)
    assert metrics["test/mask_mse"] == pytest.approx(float(mask_mse(pred, body).mean()), rel=1e-4)
    assert metrics["test/visible_mask_mse"] == pytest.approx(float(mask_mse(pred, visible).mean()), rel=1e-4)
    assert metrics["test/robot_pixel_frac"] == pytest.approx(float(body.mean()))
    assert "test/chamfer_l2" not in metrics  # n_3d_poses=0: no 3-D scores (not NaN ones)
    assert all(np.isfinite(v) for v in metrics.values())


def test_scene_batches_carry_the_body_the_damage_task_scores_against_and_old_scene_caches_are_refused(tmp_path):

    bg = SceneBackground(families="occluded", **SMALL)
    dm = SimDataModule(resolution=64, n_train=4, n_val=2, n_test=4, seed=0, cache_dir=str(tmp_path),
                       background=bg, progress=False)
    dm.setup()
    r = dm.renders["test"]
    sample = dm.dataset("test")[1]
    assert torch.equal(sample["body"][0].bool(), torch.from_numpy(r.body_mask[1]))
    assert torch.equal(sample["mask"][0].bool(), torch.from_numpy(r.robot_mask[1]))

    class Empty:  # a self-model that predicts nothing: its error per frame is the truth's share of pixels
        def render_images(self, q):
            return torch.zeros(len(q), 1, 64, 64)

    errors = ground_truth_errors(Empty(), dm.loader("test", batch_size=2))
    assert torch.allclose(errors, torch.from_numpy(r.body_mask.mean((1, 2))).float())
    old = RenderSet(r.q, r.rgb, r.robot_mask, r.geometry_mask, r.ee)  # a scene file of an older version
    with pytest.raises(CacheInvalidError, match="body masks"):
        check_renders(old, {"scene": bg.cache_spec(), "count": 4})
    check_renders(old, {"count": 4})  # a white-wall file needs none


def _render_with_two_workers() -> np.ndarray:
    sim = ArmSimulator(resolution=32)
    try:
        q = sim.sample_valid_poses(4, 3)
        return SceneBackground(families="mixed", **{**SMALL, "workers": 2}).render_split(
            sim, q, "train", 0, progress=False).rgb
    finally:
        sim.close()


def test_scene_workers_start_inside_a_joblib_sweep_job():
    """A Hydra joblib sweep runs each job in a loky worker, whose start method is loky's own: the rendering
    workers still start there (the fork server once died on it) and give the frames rendered elsewhere."""

    here = _render_with_two_workers()
    (there,) = joblib.Parallel(n_jobs=2, backend="loky")(joblib.delayed(_render_with_two_workers)() for _ in "x")
    assert np.array_equal(here, there)


def test_sample_camera_draws_what_sample_scene_drew_before_it_was_factored_out():
    """Per-frame scenes keep their bytes: the camera's draws are the same numbers, in the same order, leaving
    the generator where the inline draws left it."""
    ranges = SceneRanges().checked()
    for seed in range(5):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        shift, rotvec, fov = sample_camera(a, ranges)
        old_shift = b.normal(0, ranges.camera_shift_m, size=3)
        axis = b.normal(size=3)
        axis = axis / np.linalg.norm(axis)
        old_rotvec = axis * math.radians(b.normal(0, ranges.camera_rotation_deg))
        old_fov = float(b.normal(0, ranges.fov_jitter_deg))
        assert np.array_equal(shift, old_shift) and np.array_equal(rotvec, old_rotvec) and fov == old_fov
        assert a.bit_generator.state == b.bit_generator.state
