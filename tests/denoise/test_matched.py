import pytest
import torch
from hydra.utils import instantiate

from selfmodel.corrupt.noise import GaussianBlur, GaussianNoise, RandomCorruption
from selfmodel.denoise.matched import MatchedDenoiser
from tests.helpers import compose_config


def test_pipeline_ffksm_denoised_matches_the_filter_to_the_configured_noise(tmp_path):
    cfg = compose_config(tmp_path, tmp_path, ["pipeline=ffksm_denoised", "noise=blur", "noise.sigma=2"])
    assert cfg.pipeline_name == "ffksm_denoised"
    den = instantiate(cfg.denoise)
    assert type(den.filter).__name__ == "Wiener" and float(den.filter.log_sigma.detach().exp()) == pytest.approx(2.0)
    cfg = compose_config(tmp_path, tmp_path, ["pipeline=ffksm_denoised", "noise=gauss", "noise.sigma=25"])
    assert type(instantiate(cfg.denoise).filter).__name__ == "NLM"
    cfg = compose_config(tmp_path, tmp_path, ["pipeline=ffksm", "noise=sp"])
    assert type(instantiate(cfg.denoise)).__name__ == "Identity"
    assert cfg.segment._target_.endswith("ColorThresholdSegmenter")


def test_matched_wiener_undoes_the_known_blur():
    torch.manual_seed(0)
    x = torch.ones(1, 3, 40, 40)
    x[..., 12:28, 18:22] = 0.05
    blur = GaussianBlur(1.5)
    restored = MatchedDenoiser(blur)(blur(x))
    assert ((restored - x) ** 2).mean() < 0.5 * ((blur(x) - x) ** 2).mean()
    assert MatchedDenoiser(GaussianNoise(25.0)).filter.sigma == 25.0


def test_matched_refuses_a_corruption_drawn_per_sample():
    with pytest.raises(ValueError, match="denoise=auto"):
        MatchedDenoiser(RandomCorruption())
