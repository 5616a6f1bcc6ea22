"""IFT-SVM-guided NLM and the IF-SVM switching median: beat their baselines, persist, pass gradients."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from selfmodel.corrupt.noise import gaussian_noise, salt_and_pepper
from selfmodel.denoise.iftsvm.fit import fit_impulse_detector, fit_nlm_guide, save_nlm_guide
from selfmodel.denoise.iftsvm.fit import main as fit_main
from selfmodel.denoise.iftsvm.guided_nlm import IFTSVMGuidedNLM
from selfmodel.denoise.iftsvm.scenes import robot_scenes
from selfmodel.denoise.iftsvm.svm import WEIGHTS_DIR, save_fitted
from selfmodel.denoise.iftsvm.switching_median import MODEL_NAME as MEDIAN_MODEL
from selfmodel.denoise.iftsvm.switching_median import IFTSVMSwitchingMedian, adaptive_replacement
from selfmodel.denoise.median import median_filter
from selfmodel.denoise.nlm import nlm
from selfmodel.metrics.image import psnr

CONF = Path(__file__).resolve().parents[2] / "conf" / "denoise"


@pytest.fixture(scope="module")
def held_out() -> torch.Tensor:
    # Drawn scenes (no GL needed), seeds the shipped fit never saw; half white wall, half clutter.
    return robot_scenes(6, torch.Generator().manual_seed(12345), size=64)[0]


def _mean_psnr(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(psnr(a.clamp(0, 1), b).mean())


def test_shipped_guided_nlm_beats_best_single_h(held_out: torch.Tensor) -> None:
    y = gaussian_noise(held_out, 25.0, torch.Generator().manual_seed(1))
    model = IFTSVMGuidedNLM(sigma=25.0)
    with torch.no_grad():
        out = model(y)
    assert out.shape == y.shape and out.min() >= 0 and out.max() <= 1
    p = model.pair
    singles = {f: _mean_psnr(nlm(y, 25.0 * f, p.patch_size, p.search_size, 25.0), held_out)
               for f in (0.5, 0.6, 0.7, 0.8, 0.9, 1.0)}
    assert _mean_psnr(out, held_out) > max(singles.values())


def test_shipped_switching_median_beats_plain_median(held_out: torch.Tensor) -> None:
    model = IFTSVMSwitchingMedian()
    for p in (0.1, 0.3):
        y = salt_and_pepper(held_out, p, torch.Generator().manual_seed(2))
        with torch.no_grad():
            out = model(y)
        assert _mean_psnr(out, held_out) > _mean_psnr(median_filter(y, 3), held_out) + 1.0


def test_refit_save_load_round_trip(tmp_path: Path) -> None:
    g = torch.Generator().manual_seed(0)
    clean, _ = robot_scenes(3, g, size=48)
    guide = fit_nlm_guide(clean, [25.0], g, n_pixels=400, reduced=50)
    path = save_nlm_guide(guide, tmp_path / "nlm.pt")
    loaded = IFTSVMGuidedNLM(weights=str(path), sigma=25.0)
    guide.sigma = 25.0
    y = gaussian_noise(clean[:1], 25.0, g)
    with torch.no_grad():
        torch.testing.assert_close(loaded(y), guide(y))
    med = fit_impulse_detector(clean, [0.2], g, n_pixels=400, reduced=50)
    mpath = save_fitted(med, tmp_path / "median.pt", MEDIAN_MODEL, {})
    y = salt_and_pepper(clean[:1], 0.2, g)
    with torch.no_grad():
        torch.testing.assert_close(IFTSVMSwitchingMedian(weights=str(mpath))(y), med(y))
    # A file of the other filter, a missing file and garbage are refused with one clear line.
    with pytest.raises(ValueError, match="expected 'nlm_iftsvm"):
        IFTSVMGuidedNLM(weights=str(mpath))
    with pytest.raises(FileNotFoundError, match="selfmodel.denoise.iftsvm.fit"):
        IFTSVMSwitchingMedian(weights=str(tmp_path / "missing.pt"))
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="not a fitted"):
        IFTSVMSwitchingMedian(weights=str(tmp_path / "junk.pt"))


def test_gradients_reach_input_and_blend_parameters(held_out: torch.Tensor) -> None:
    x = held_out[:1]  # the whole scene: on a clipped white wall both NLM strengths agree exactly
    for model, y in (
        (IFTSVMGuidedNLM(sigma=25.0), gaussian_noise(x, 25.0, torch.Generator().manual_seed(3))),
        (IFTSVMSwitchingMedian(), salt_and_pepper(x, 0.2, torch.Generator().manual_seed(3))),
    ):
        y = y.clone().requires_grad_(True)
        model(y).sum().backward()
        assert y.grad is not None and torch.isfinite(y.grad).all() and y.grad.abs().sum() > 0
        assert model.sharpness.grad is not None and model.sharpness.grad.abs() > 0
        assert model.bias.grad is not None and model.bias.grad.abs() > 0


def test_configs_instantiate_the_shipped_models() -> None:
    assert (WEIGHTS_DIR / "nlm_iftsvm.pt").stat().st_size < 500_000
    assert (WEIGHTS_DIR / "median_iftsvm.pt").stat().st_size < 500_000
    nlm_f = instantiate(OmegaConf.load(CONF / "nlm_iftsvm.yaml"))
    med_f = instantiate(OmegaConf.load(CONF / "median_iftsvm.yaml"))
    assert isinstance(nlm_f, IFTSVMGuidedNLM) and nlm_f.svm.fitted
    assert isinstance(med_f, IFTSVMSwitchingMedian) and med_f.svm.fitted


def test_bad_parameters() -> None:
    with pytest.raises(ValueError, match="sigma"):
        IFTSVMGuidedNLM(sigma=-1.0)
    with pytest.raises(ValueError, match="threshold"):
        IFTSVMSwitchingMedian(threshold=1.5)
    with pytest.raises(ValueError, match="no fitted"):
        IFTSVMSwitchingMedian(weights=None)(torch.rand(1, 3, 16, 16))
    with pytest.raises(ValueError, match="B, C, H, W"):
        IFTSVMGuidedNLM()(torch.rand(3, 16, 16))


def test_adaptive_replacement_takes_the_smallest_window_with_clean_pixels() -> None:
    x = torch.arange(11 * 11, dtype=torch.float32).reshape(1, 1, 11, 11) / 121
    flagged = torch.zeros(1, 1, 11, 11, dtype=torch.bool)
    flagged[..., 4:7, 4:7] = True  # the 3×3 around (5, 5) is all flagged; its 5×5 ring is not
    flagged[..., 0, 0] = True  # a flagged corner with clean neighbours
    cand = torch.zeros_like(flagged)
    cand[..., 5, 5] = cand[..., 0, 0] = cand[..., 5, 4] = True
    out = adaptive_replacement(x, flagged, cand)
    ring = x[0, 0, 3:8, 3:8][~flagged[0, 0, 3:8, 3:8]]
    assert out[0, 0, 5, 5] == ring.median()  # (5, 5): the 5×5 ring, lower median of 16
    assert out[0, 0, 5, 4] == x[0, 0, 4:7, 3:6][~flagged[0, 0, 4:7, 3:6]].median()  # its 3×3 has a clean column
    # (0, 0) with the reflect border: (0, 1) and (1, 0) twice, (1, 1) four times
    v = x[0, 0]
    assert out[0, 0, 0, 0] == torch.stack([v[0, 1]] * 2 + [v[1, 0]] * 2 + [v[1, 1]] * 4).median()
    untouched = ~cand
    assert torch.equal(out[untouched], x[untouched])
    all_flagged = adaptive_replacement(x, torch.ones_like(flagged), cand)  # nothing clean: the plain 7×7 median
    assert all_flagged[0, 0, 5, 5] == x[0, 0, 2:9, 2:9].median()


def test_fit_command_arguments_are_hydra_overrides_with_one_line_errors(capsys) -> None:
    for argv in (["images=1"], ["images=x"], ["scenes=photos"], ["report=maybe"], ["imagez=3"]):
        assert fit_main(argv) == 2, argv
    assert capsys.readouterr().err.strip().splitlines() == [
        "error: images must be >= 2, got 1",
        "error: images must be an integer, got 'x'",
        "error: scenes must be one of ['arm', 'synthetic'], got 'photos'",
        "error: report must be true or false, got 'maybe'",
        "error: Could not override 'imagez'. Key 'imagez' is not in struct; to append to your config use +imagez=3",
    ]
    assert fit_main(["--help"]) == 0 and "python -m selfmodel.denoise.iftsvm.fit" in capsys.readouterr().out
