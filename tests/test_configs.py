"""Every documented combination of config groups composes and instantiates (no training)."""

import pytest
from hydra.utils import instantiate

from selfmodel.base.builders import instantiate_optional
from tests.helpers import compose_config

COMBINATIONS = [
    [],
    ["noise=sp", "noise.p=0.1"],
    ["noise=blur", "noise.sigma=2"],
    ["noise=gauss", "noise.sigma=25", "denoise=nlm_iftsvm"],
    ["background=clutter"],
    ["background=photos"],
    ["pipeline=ffksm", "corruption=sp_10"],
    ["pipeline=ffksm_denoised", "corruption=blur_2"],
    ["pipeline=ours", "corruption=gauss_25", "background=clutter"],
    ["denoise=auto", "noise=random"],
    ["denoise=auto", "denoise/sp=median"],
    ["denoise=median_iftsvm"],
    ["model=segmenter"],
    ["model=denoise", "denoise=wiener"],
    ["experiment=paper"],
    ["logger=tensorboard"],
    ["logger=wandb"],
    ["trainer=ddp"],
]


@pytest.mark.parametrize("overrides", COMBINATIONS, ids=lambda o: " ".join(o) or "defaults")
def test_documented_combinations_compose_and_instantiate(overrides, tmp_path):
    cfg = compose_config(tmp_path, tmp_path, overrides)
    for group in ("noise", "background", "denoise", "segment"):
        instantiate_optional(cfg.get(group))
    assert cfg.model.kind in ("ffksm", "segmenter", "denoise")
    if cfg.model.kind != "denoise":
        assert "_target_" in cfg.model.module


def test_corruption_presets_set_type_and_level(tmp_path):
    cfg = compose_config(tmp_path, tmp_path, ["corruption=sp_10"])
    noise = instantiate(cfg.noise)
    assert noise.kind == "sp" and noise.p == 0.1
    cfg = compose_config(tmp_path, tmp_path, ["corruption=gauss_25"])
    assert instantiate(cfg.noise).sigma == 25.0


def test_model_segmenter_trains_in_clutter_under_random_corruptions_unless_told_otherwise(tmp_path):
    cfg = compose_config(tmp_path, tmp_path, ["model=segmenter"])
    assert cfg.background._target_.endswith("ProceduralBackground")
    assert cfg.noise._target_.endswith("RandomCorruption")
    cfg = compose_config(tmp_path, tmp_path, ["model=segmenter", "background=white", "noise=none"])
    assert cfg.background._target_.endswith("WhiteBackground")
    assert cfg.noise._target_.endswith("NoCorruption")


def test_an_experiment_preset_overrides_the_main_config_s_own_values(tmp_path):
    """The presets change top-level keys (num_threads, tasks); the main config must not win over them."""
    cfg = compose_config(tmp_path, tmp_path, ["experiment=paper_grid", "hydra.mode=RUN", "corruption=sp_10"])
    assert cfg.num_threads == 1
    assert list(cfg.tasks.run) == ["trajectory", "damage"] and list(cfg.tasks.corruptions) == ["sp_10"]
    assert cfg.corruption_name == "sp_10"
    assert cfg.data.fresh_each_epoch is False and cfg.model.module.decay_steps == cfg.trainer.max_steps
    assert compose_config(tmp_path, tmp_path, ["num_threads=2", "experiment=paper_grid", "hydra.mode=RUN"]
                          ).num_threads == 2  # the command line still wins


def test_model_segmenter_trains_on_one_thread_with_its_data_made_in_a_worker(tmp_path):
    cfg = compose_config(tmp_path, tmp_path, ["model=segmenter"])
    assert cfg.num_threads == 1 and cfg.data.num_workers == 1 and cfg.model.module.width == 12
    cfg = compose_config(tmp_path, tmp_path, ["model=segmenter", "num_threads=2", "data.num_workers=0"])
    assert cfg.num_threads == 2 and cfg.data.num_workers == 0
