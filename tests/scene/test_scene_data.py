"""background=scene through the datamodule: cache, seeds, effects off, occlusion family, config errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from selfmodel.background.scene import SceneBackground
from selfmodel.data.sim import SimDataModule

ALL_OFF = {
    "scene": {"backdrops": [0, 0], "table": False, "clutter_behind": [0, 0], "clutter_front": [0, 0],
              "lights": [0, 0], "arm_colours": [], "camera_shift_m": 0.0, "camera_rotation_deg": 0.0,
              "fov_jitter_deg": 0.0},
    "sensor": {"enabled": []},
}
SMALL = {"width": 80, "height": 64, "texture_size": 16, "textures_per_family": 1, "shadow_size": 256, "workers": 1}


def _dm(tmp_path, background, n=6, seed=0, resolution=32) -> SimDataModule:
    dm = SimDataModule(resolution=resolution, n_train=n, n_val=2, n_test=2, seed=seed, cache_dir=str(tmp_path),
                       background=background, progress=False)
    dm.setup()
    return dm


def test_every_effect_off_equals_the_white_wall_datamodule(tmp_path):
    bg = SceneBackground(families="random", width=32, height=32, workers=1, **ALL_OFF)
    scene, white = _dm(tmp_path / "a", bg), _dm(tmp_path / "b", None)
    for split in ("train", "test"):
        a, b = scene.renders[split], white.renders[split]
        assert np.array_equal(a.rgb, b.rgb)
        assert np.array_equal(a.robot_mask, b.robot_mask)
        assert np.array_equal(a.q, b.q)


def test_scene_frames_are_cached_seeded_and_the_mask_is_visible_robot(tmp_path):
    bg = SceneBackground(families="mixed", **SMALL)
    a = _dm(tmp_path, bg)
    assert a.rendered_splits == ["train", "val", "test"]
    again = _dm(tmp_path, SceneBackground(families="mixed", **SMALL))
    assert again.rendered_splits == []  # from the cache
    assert np.array_equal(a.renders["train"].rgb, again.renders["train"].rgb)
    fresh = _dm(tmp_path / "fresh", SceneBackground(families="mixed", **SMALL))
    assert np.array_equal(a.renders["train"].rgb, fresh.renders["train"].rgb)  # same seed, same frames
    other = _dm(tmp_path / "other", SceneBackground(families="mixed", seed_offset=1, **SMALL))
    assert not np.array_equal(a.renders["train"].rgb, other.renders["train"].rgb)
    r = a.renders["train"]
    assert r.rgb.shape == (6, 32, 32, 3) and r.robot_mask.shape == (6, 32, 32)
    assert (r.robot_mask & ~r.geometry_mask).sum() == 0
    sample = a.dataset("train")[0]
    assert sample["image"].shape == (3, 32, 32) and sample["mask"].sum() > 0
    # The frame is the rendered scene, not a white wall.
    assert (r.rgb[~r.geometry_mask] < 250).mean() > 0.5


def test_two_rendering_workers_give_the_frames_of_one(tmp_path):
    """Frames rendered by worker processes (forked from the fork server) are the in-process frames."""
    from sim.arm import ArmSimulator

    sim32 = ArmSimulator(resolution=32)
    q = sim32.sample_valid_poses(8, 3)
    one = SceneBackground(families="mixed", **SMALL).render_split(sim32, q, "train", 0, progress=False)
    two = SceneBackground(families="mixed", **{**SMALL, "workers": 2}).render_split(sim32, q, "train", 0,
                                                                                    progress=False)
    for field in ("rgb", "robot_mask", "geometry_mask", "q", "ee"):
        assert np.array_equal(getattr(one, field), getattr(two, field)), field
    assert one.rgb.std() > 5
    sim32.close()


def test_occluded_family_covers_a_tenth_to_two_fifths_of_the_arm(tmp_path):
    from selfmodel.background.scene_worker import SceneWorker
    from sim.arm import ArmSimulator

    bg = SceneBackground(families="occluded", **{**SMALL, "height": 64, "width": 64})
    sim = ArmSimulator(resolution=64)
    worker = SceneWorker(bg, sim)
    q = sim.sample_valid_poses(8, 3)
    covered = []
    for i in range(len(q)):
        mask = worker.frame(i, q, "test", 0)[1]
        full = worker.renderer.robot_only_mask().sum()  # the same scene and pose with the scene hidden
        covered.append(1 - mask.sum() / max(full, 1))
    covered = np.array(covered)
    assert ((covered >= 0.1) & (covered <= 0.4)).mean() >= 0.6, covered  # redrawn until in range
    worker.close()
    sim.close()


def test_scene_config_loads_and_bad_values_fail_naming_the_key():
    cfg = OmegaConf.load("conf/background/scene.yaml")
    kwargs = {k: v for k, v in OmegaConf.to_container(cfg, resolve=True).items() if k != "_target_"}
    bg = SceneBackground(**kwargs)
    assert bg.families[0] == "random" and len(bg.families) == 11
    with pytest.raises(ValueError, match=r"^background\.scene\.bogus is not a scene setting"):
        SceneBackground(scene={"bogus": 1})
    with pytest.raises(ValueError, match=r"^background\.scene\.table must be true or false"):
        SceneBackground(scene={"table": "maybe"})
    with pytest.raises(ValueError, match=r"^background\.scene\.clutter_front must be a \[low, high\] pair"):
        SceneBackground(scene={"clutter_front": "2"})
    with pytest.raises(ValueError, match="background.families"):
        SceneBackground(families="nope")
    with pytest.raises(ValueError, match="background.textures"):
        SceneBackground(textures="web")
    with pytest.raises(ValueError, match="background.dir"):
        SceneBackground(textures="dir")
    with pytest.raises(ValueError, match="background.sensor.jpeg_quality"):
        SceneBackground(sensor={"jpeg_quality": [50, 200]})
    with pytest.raises(ValueError, match="composited"):
        SceneBackground().sample(None, 8, 8)


def test_background_scene_composes_with_the_segmenter_and_data_labelled_with_evaluate(tmp_path):
    from hydra.utils import instantiate

    from tests.helpers import compose_config

    cfg = compose_config(tmp_path, tmp_path, ["model=segmenter", "background=scene", "background.workers=1"])
    bg = instantiate(cfg.background)
    assert isinstance(bg, SceneBackground) and bg.renders_scenes and bg.workers == 1
    cfg = compose_config(tmp_path, tmp_path, ["model=segmenter", "data=labelled", "data.path=/nowhere"])
    assert cfg.data._target_.endswith("LabelledDataModule") and cfg.data.apply_noise is False


def test_a_mix_pastes_the_white_wall_render_onto_the_composite_background(tmp_path):
    from selfmodel.background.composited import ProceduralBackground

    bg = SceneBackground(families="random", composite_share=0.5, composite=ProceduralBackground("blobs"), **SMALL)
    scene, white = _dm(tmp_path / "mix", bg, n=12), _dm(tmp_path / "white", None, n=12)
    composited = [i for i in range(12) if bg.family_of(0, "train", i) == "composite"]
    assert 0 < len(composited) < 12
    a, b = scene.renders["train"], white.renders["train"]
    for i in range(12):
        same_fg = np.array_equal(a.rgb[i][b.geometry_mask[i]], b.rgb[i][b.geometry_mask[i]])
        assert same_fg == (i in composited)  # the arm exactly as on the white wall only when composited
        if i in composited:
            assert np.array_equal(a.robot_mask[i], b.robot_mask[i])
            assert (a.rgb[i][~b.geometry_mask[i]] < 250).any()  # and not on white
    with pytest.raises(ValueError, match="background.composite"):
        SceneBackground(composite_share=0.5)


def test_fresh_composites_are_pasted_per_sample_and_epoch_and_the_scenes_left_as_rendered(tmp_path):
    from selfmodel.background.composited import ProceduralBackground

    kw = {"families": "random", "composite_share": 0.5, **SMALL}
    cached = SceneBackground(composite=ProceduralBackground("blobs"), **kw)
    fresh = SceneBackground(composite=ProceduralBackground("blobs"), composite_fresh=True, **kw)
    assert fresh.cache_spec() == cached.cache_spec()  # the same cached frames either way
    a, b = _dm(tmp_path, cached, n=12), _dm(tmp_path, fresh, n=12)
    flags = fresh.composite_frames(0, "train", 12)
    assert list(flags) == [fresh.family_of(0, "train", i) == "composite" for i in range(12)] and 0 < flags.sum() < 12
    da, db = a.dataset("train"), b.dataset("train")
    geom = b.renders["train"].geometry_mask
    for i in range(12):
        sa, sb, sb1 = da[(i, 0)], db[(i, 0)], db[(i, 1)]
        assert torch.equal(sa["mask"], sb["mask"])
        arm = torch.from_numpy(geom[i])[None].expand(3, -1, -1)
        assert torch.equal(sa["clean"][arm], sb["clean"][arm])  # the arm as rendered
        if flags[i]:  # another background than the cached one, and another in the next epoch
            assert not torch.equal(sa["clean"][~arm], sb["clean"][~arm])
            assert not torch.equal(sb["clean"][~arm], sb1["clean"][~arm])
        else:  # a scene: exactly the render, every epoch
            assert torch.equal(sa["clean"], sb["clean"]) and torch.equal(sb["clean"], sb1["clean"])
    assert not SceneBackground(composite_fresh=True, **SMALL).composite_fresh  # no share: nothing to paste
