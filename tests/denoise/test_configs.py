from pathlib import Path

import pytest
import torch
from hydra.utils import get_class, instantiate
from omegaconf import OmegaConf

from selfmodel.base.checks import check_image
from selfmodel.corrupt.noise import GaussianBlur, GaussianNoise, NoCorruption, RandomCorruption, SaltAndPepper
from selfmodel.denoise import NLM, Identity, Median, Wiener, check_denoiser_name
from selfmodel.denoise.auto import AUTO_NLM_SEARCH, AutoDenoiser
from selfmodel.denoise.detect import GAUSS
from selfmodel.denoise.iftsvm.guided_nlm import IFTSVMGuidedNLM
from selfmodel.denoise.registry import DENOISERS, option_of_class
from tests.helpers import compose_config

CONF = Path(__file__).resolve().parents[2] / "conf"


@pytest.mark.parametrize(
    ("name", "override", "cls", "attr", "value"),
    [
        ("sp", {"p": 0.1}, SaltAndPepper, "p", 0.1),
        ("blur", {"sigma": 2}, GaussianBlur, "sigma", 2.0),
        ("gauss", {"sigma": 25}, GaussianNoise, "sigma", 25.0),
        ("none", {}, NoCorruption, None, None),
        ("random", {}, RandomCorruption, None, None),
    ],
)
def test_noise_configs_take_the_documented_overrides(name, override, cls, attr, value):
    cfg = OmegaConf.merge(OmegaConf.load(CONF / "noise" / f"{name}.yaml"), override)
    m = instantiate(cfg)
    assert isinstance(m, cls)
    if attr:
        assert getattr(m, attr) == value
    assert m(torch.rand(1, 3, 16, 16), torch.Generator().manual_seed(0)).shape == (1, 3, 16, 16)


def test_noise_config_rejects_bad_level():
    cfg = OmegaConf.merge(OmegaConf.load(CONF / "noise" / "sp.yaml"), {"p": 2.0})
    with pytest.raises(Exception, match=r"noise.p must be in \[0, 1\], got 2.0"):
        instantiate(cfg)


@pytest.mark.parametrize(
    ("name", "cls"),
    [("none", Identity), ("wiener", Wiener), ("median", Median), ("nlm", NLM), ("auto", AutoDenoiser)],
)
def test_denoise_configs_instantiate(name, cls, tmp_path):
    m = instantiate(compose_config(tmp_path, tmp_path, [f"denoise={name}"]).denoise)
    assert isinstance(m, cls)
    x = torch.rand(2, 3, 32, 32)
    assert m(x).shape == x.shape


def test_one_registry_names_every_denoise_config_and_its_class(tmp_path):
    # conf/denoise/<name>.yaml <-> DENOISERS[name], and each config targets the class itself (no re-export)
    assert sorted(p.stem for p in (CONF / "denoise").glob("*.yaml")) == sorted(DENOISERS)
    for name, target in DENOISERS.items():
        node = compose_config(tmp_path, tmp_path, [f"denoise={name}"]).denoise
        assert node._target_ == target, name
        cls = get_class(target)
        assert f"{cls.__module__}.{cls.__qualname__}" == target, name
    assert option_of_class()["AutoDenoiser"] == "auto" and option_of_class()["IFTSVMGuidedNLM"] == "nlm_iftsvm"


class _PlainFilter(torch.nn.Module):
    def forward(self, x):
        check_image(x)
        return x * 0.5


def test_auto_accepts_filters_without_a_level_argument():
    auto = AutoDenoiser(gauss=_PlainFilter())
    x = torch.full((1, 3, 32, 32), 0.5) + 0.1 * torch.randn(
        1, 3, 32, 32, generator=torch.Generator().manual_seed(0)
    )
    out = auto(x.clamp(0, 1))
    assert auto.last_detection.kind.item() == 3 and torch.allclose(out, x.clamp(0, 1) * 0.5)


def test_unknown_filter_name():
    assert check_denoiser_name("nlm") == "nlm"
    with pytest.raises(ValueError, match="unknown denoiser 'bm3d'; allowed: none, wiener"):
        check_denoiser_name("bm3d")



def test_auto_routes_gaussian_noise_to_the_7x7_nlm_wherever_it_is_composed(tmp_path):
    # denoise=auto's NLM window (7x7, chosen on validation masks: bench/nlm_window.py) reaches every
    # composition that runs the router with its default Gaussian route; denoise=nlm keeps its 13x13
    routers = {
        "denoise=auto": compose_config(tmp_path, tmp_path, ["denoise=auto"]).denoise,
        "denoise/gauss=nlm": compose_config(tmp_path, tmp_path, ["denoise=auto", "denoise/gauss=nlm"]).denoise,
        "pipeline=ours_nlm": compose_config(tmp_path, tmp_path, ["pipeline=ours_nlm"]).denoise,
        "model=segmenter": compose_config(tmp_path, tmp_path, ["model=segmenter"]).model.evaluation.denoise,
        "class default": None,
    }
    for where, node in routers.items():
        auto = AutoDenoiser() if node is None else instantiate(node)
        assert type(auto.nlm) is NLM and auto.nlm.search_size == AUTO_NLM_SEARCH == 7, where
    nlm_cfg = compose_config(tmp_path, tmp_path, ["denoise=nlm"]).denoise
    assert instantiate(nlm_cfg).search_size == 13

    x = torch.rand(1, 3, 8, 8, generator=torch.Generator().manual_seed(1))
    x = torch.nn.functional.interpolate(x, size=(48, 48), mode="bilinear", align_corners=False)
    y = GaussianNoise(25.0)(x, torch.Generator().manual_seed(2))
    auto = AutoDenoiser()
    out, det = auto.route(y)
    assert int(det.kind[0]) == GAUSS
    assert torch.allclose(out, NLM(search_size=7)(y, det.level), atol=1e-6)
    assert not torch.allclose(out, NLM(search_size=13)(y, det.level), atol=1e-3)


def test_pipeline_ours_routes_gaussian_noise_to_the_iftsvm_guided_nlm(tmp_path):
    # the paper's method as written: NLM refined by the IFT-SVM, given the detector's sigma
    for overrides in (["pipeline=ours"], ["denoise=auto", "denoise/gauss=nlm_iftsvm"]):
        auto = instantiate(compose_config(tmp_path, tmp_path, overrides).denoise)
        assert isinstance(auto.nlm, IFTSVMGuidedNLM), overrides
    x = torch.rand(1, 3, 8, 8, generator=torch.Generator().manual_seed(1))
    x = torch.nn.functional.interpolate(x, size=(48, 48), mode="bilinear", align_corners=False)
    y = GaussianNoise(25.0)(x, torch.Generator().manual_seed(2))
    with torch.no_grad():
        out, det = auto.route(y)
        assert int(det.kind[0]) == GAUSS
        assert torch.allclose(out, IFTSVMGuidedNLM()(y, det.level), atol=1e-6)
    assert not torch.allclose(out, NLM(search_size=7)(y, det.level), atol=1e-3)
    no_filter = compose_config(tmp_path, tmp_path, ["pipeline=ours_no_denoise"])
    assert isinstance(instantiate(no_filter.denoise), Identity) and no_filter.segment.frame_ckpt_path == "default"
    with pytest.raises(Exception, match=r"pick one with denoise/gauss=nlm\|nlm_iftsvm, got 'nlm'"):
        instantiate(compose_config(tmp_path, tmp_path, ["denoise=auto", "denoise.gauss=nlm"]).denoise)
