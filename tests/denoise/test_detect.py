
import pytest
import torch
from hydra.utils import instantiate

from selfmodel.background.composited import ProceduralBackground
from selfmodel.corrupt.noise import CORRUPTIONS, gaussian_blur, gaussian_noise, salt_and_pepper
from selfmodel.denoise import Median
from selfmodel.denoise.auto import AutoDenoiser
from selfmodel.denoise.detect import detect_accuracy, detect_corruption
from selfmodel.denoise.estimate import estimate_noise_sigma
from selfmodel.denoise.iftsvm.switching_median import IFTSVMSwitchingMedian
from selfmodel.metrics.image import psnr
from tests.denoise._images import robot_like
from tests.helpers import compose_config

GRID = [("none", 0)] + [("blur", s) for s in (1.5, 3.0)] + [("sp", p) for p in (0.02, 0.1, 0.3)]
GRID += [("gauss", s) for s in (10.0, 25.0, 50.0)]


def _corrupt(x, kind, level, seed):
    g = torch.Generator().manual_seed(seed)
    if kind == "blur":
        return gaussian_blur(x, level)
    if kind == "sp":
        return salt_and_pepper(x, level, g)
    if kind == "gauss":
        return gaussian_noise(x, level, g)
    return x


def test_detector_names_corruption_on_held_out_images():
    # Held out: seeds never used while the thresholds were chosen; white and cluttered backgrounds.
    hits, total = 0, 0
    for clutter in (False, True):
        x, _ = robot_like(3, clutter=clutter, seed=100 + clutter, size=64)
        for i, (kind, level) in enumerate(GRID):
            y = (_corrupt(x, kind, level, i) * 255).round() / 255  # 8-bit like a camera
            det = detect_corruption(y)
            hits += int((det.kind == CORRUPTIONS.index(kind)).sum())
            total += x.shape[0]
            if kind == "sp":
                assert (det.level - level).abs().max() < 0.35 * level
            if kind == "gauss":
                assert (det.level - level).abs().max() < 0.3 * level
    assert hits / total >= 0.95


def test_auto_routes_each_image_to_its_filter():
    x, _ = robot_like(4, clutter=True, seed=7, size=64)
    kinds = ["none", "blur", "sp", "gauss"]
    y = torch.cat(
        [
            _corrupt(x[i : i + 1], k, {"none": 0, "blur": 1.5, "sp": 0.1, "gauss": 25}[k], i)
            for i, k in enumerate(kinds)
        ]
    )
    auto = AutoDenoiser()
    out = auto(y)
    assert auto.last_detection.kind.tolist() == [0, 1, 2, 3]
    assert detect_accuracy(auto.last_detection.kind, torch.arange(4)) == 1.0
    assert torch.equal(out[0], y[0])  # clean image untouched
    gain = psnr(out, x) - psnr(y, x)
    assert (gain[1:] > 1.0).all()
    # Routing inside a batch gives what each filter gives alone.
    assert torch.allclose(out[2:3], auto.sp_filter(y[2:3]))



def test_auto_sends_salt_and_pepper_to_the_switching_median_unless_told_otherwise(tmp_path):
    switching = instantiate(compose_config(tmp_path, tmp_path, ["denoise=auto"]).denoise)
    plain = instantiate(compose_config(tmp_path, tmp_path, ["denoise=auto", "denoise/sp=median"]).denoise)
    assert isinstance(switching.sp_filter, IFTSVMSwitchingMedian)
    assert isinstance(AutoDenoiser().sp_filter, IFTSVMSwitchingMedian)
    assert type(plain.sp_filter) is Median and plain.sp_filter.kernel_size == 3
    x, _ = robot_like(4, clutter=True, seed=11, size=64)
    for p in (0.1, 0.3):
        y = (salt_and_pepper(x, p, torch.Generator().manual_seed(5)) * 255).round() / 255
        with torch.no_grad():
            a, b = switching(y), plain(y)
        assert (switching.last_detection.kind == CORRUPTIONS.index("sp")).all()
        assert (psnr(a, x) > psnr(b, x) + 2).all(), p
    with pytest.raises(Exception, match="Could not find 'denoise/sp/bm3d'"):
        compose_config(tmp_path, tmp_path, ["denoise=auto", "denoise/sp=bm3d"])


def test_fine_textures_are_less_often_noise_but_noise_on_them_is():
    # The clutter families that read as Gaussian noise to the Haar estimator alone (no robot, no blur).
    for fam in ("stripes", "fractal"):
        bg = ProceduralBackground(families=fam, blur_prob=0.0)
        g = torch.Generator().manual_seed(3)
        x = (torch.stack([bg.sample(g, 64, 64) for _ in range(16)]).float() * 255).round() / 255
        plain = int((estimate_noise_sigma(x) > 4.0).sum())
        called = int((detect_corruption(x).kind == CORRUPTIONS.index("gauss")).sum())
        assert plain >= 5 and called <= plain * 0.7, (fam, plain, called)
        y = (gaussian_noise(x, 10.0, torch.Generator().manual_seed(1)) * 255).round() / 255
        assert (detect_corruption(y).kind == CORRUPTIONS.index("gauss")).all(), fam


def test_the_former_string_choice_of_the_sp_filter_is_refused_with_the_new_override(tmp_path):
    node = compose_config(tmp_path, tmp_path, ["denoise=auto", "denoise.sp=median"]).denoise
    with pytest.raises(Exception, match=r"pick one with denoise/sp=median_iftsvm\|median, got 'median'"):
        instantiate(node)
