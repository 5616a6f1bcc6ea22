import pytest
import torch

from selfmodel.corrupt.noise import gaussian_noise, salt_and_pepper
from selfmodel.denoise import NLM, Median
from selfmodel.denoise.auto import AutoDenoiser
from selfmodel.denoise.tune.loss import morphology_loss, soft_colour_mask, tune_denoiser
from selfmodel.denoise.tuned_file import load_tuned, save_tuned
from tests.denoise._images import robot_like


def test_soft_mask_approaches_the_threshold():
    x = torch.tensor([0.0, 0.3, 0.4, 1.0]).view(1, 1, 1, 4).expand(1, 3, 1, 4)
    m = soft_colour_mask(x, 0.35, 0.01)
    assert m[0, 0, 0, 0] > 0.99 and m[0, 0, 0, 1] > 0.9 and m[0, 0, 0, 2] < 0.1 and m[0, 0, 0, 3] < 1e-6


def test_tuning_lowers_the_morphology_loss_and_round_trips(tmp_path):
    clean, mask = robot_like(6, clutter=True, seed=11, size=32)
    noisy = salt_and_pepper(clean, 0.2, torch.Generator().manual_seed(0))
    med = Median(3, blend=0.2)  # start far from the plain median
    res = tune_denoiser(
        med, noisy, clean, mask, steps=30, lr=0.05, batch_size=6, generator=torch.Generator().manual_seed(0)
    )
    assert res.loss_after < res.loss_before
    assert float(med.blend) > 0.5
    path = tmp_path / "tuned.pt"
    save_tuned(path, med, res)
    other = load_tuned(path, Median(3, blend=0.2))
    assert torch.equal(other.blend, med.blend)
    with pytest.raises(ValueError, match="holds parameters of"):
        load_tuned(path, NLM())
    with pytest.raises(FileNotFoundError):
        load_tuned(tmp_path / "missing.pt", med)


def test_nlm_h_gets_a_gradient_from_the_loss():
    clean, mask = robot_like(2, clutter=False, seed=12, size=32)
    noisy = gaussian_noise(clean, 30.0, torch.Generator().manual_seed(0))
    m = NLM(sigma=30.0, search_size=7)
    morphology_loss(m(noisy), clean, mask).backward()
    assert m.log_h_factor.grad is not None and m.log_h_factor.grad != 0


def test_a_file_tuned_with_another_window_is_refused(tmp_path):
    # an h tuned for a 13x13 search window means something else in a 7x7 one (denoise=auto's)
    path = tmp_path / "nlm13.pt"
    save_tuned(path, NLM(h_factor=0.9, search_size=13))
    assert float(load_tuned(path, NLM(search_size=13)).h_factor) == pytest.approx(0.9)
    with pytest.raises(ValueError, match=r"search_size 13 in the file, 7 here"):
        load_tuned(path, NLM(search_size=7))
    with pytest.raises(ValueError, match=r"search_size 13 in the file, 7 here"):
        AutoDenoiser(gauss=NLM(search_size=7, tuned_path=str(path)))
    routed = tmp_path / "auto.pt"
    save_tuned(routed, AutoDenoiser())
    load_tuned(routed, AutoDenoiser())
    with pytest.raises(ValueError, match=r"nlm.search_size 7 in the file, 13 here"):
        load_tuned(routed, AutoDenoiser(gauss=NLM(search_size=13)))
