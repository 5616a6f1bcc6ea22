import math

import pytest
import torch
import torch.nn.functional as F

from selfmodel.corrupt.noise import (
    CORRUPTIONS,
    GaussianBlur,
    GaussianNoise,
    NoCorruption,
    RandomCorruption,
    SaltAndPepper,
    corruption_code,
    gaussian_blur,
    gaussian_noise,
    salt_and_pepper,
)


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


def test_salt_and_pepper_statistics():
    x = torch.full((4, 3, 64, 64), 0.5)
    y = salt_and_pepper(x, 0.2, _gen())
    changed = (y != 0.5).all(dim=1)
    black = (y == 0).all(dim=1)
    white = (y == 1).all(dim=1)
    assert ((y == 0.5).all(dim=1) | black | white).all()  # a pixel is hit in all channels or none
    n = changed.numel()
    assert abs(changed.float().mean().item() - 0.2) < 3 * math.sqrt(0.2 * 0.8 / n)
    assert abs(black.sum().item() / changed.sum().item() - 0.5) < 0.03


def test_gaussian_noise_statistics_before_clipping():
    x = torch.full((2, 3, 64, 64), 0.5)
    n = (gaussian_noise(x, 25.0, _gen(), clip=False) - x) * 255
    assert abs(n.mean().item()) < 0.5
    assert abs(n.std().item() - 25.0) < 0.5
    y = gaussian_noise(torch.full((1, 1, 32, 32), 0.95), 50.0, _gen())
    assert y.max() == 1.0 and y.min() >= 0.0


def test_blur_equals_convolution_with_stated_kernel():
    x = torch.rand(2, 3, 20, 24, generator=_gen())
    sigma, k = 1.3, 7
    i = torch.arange(k) - k // 2
    g2 = torch.exp(-(i[:, None] ** 2 + i[None] ** 2) / (2 * sigma**2))
    g2 = g2 / g2.sum()
    ref = F.conv2d(F.pad(x, (3, 3, 3, 3), mode="reflect").reshape(6, 1, 26, 30), g2[None, None]).reshape(
        x.shape
    )
    assert torch.allclose(gaussian_blur(x, sigma, k), ref, atol=1e-6)
    assert GaussianBlur(1.0).kernel_size == 7  # 2 * ceil(3 sigma) + 1


def test_same_seed_same_corruption_and_fresh_otherwise():
    x = torch.rand(2, 3, 16, 16, generator=_gen(1))
    for m in (SaltAndPepper(0.1), GaussianNoise(10.0), RandomCorruption()):
        assert torch.equal(m(x, _gen(5)), m(x, _gen(5)))
        assert not torch.equal(m(x, _gen(5)), m(x, _gen(6)))


def test_random_corruption_reports_its_choice():
    x = torch.full((40, 3, 16, 16), 0.5)
    s = RandomCorruption(gauss_sigma=(20, 30), sp_p=(0.1, 0.2)).sample(x, _gen())
    assert set(s.kind.tolist()) == {0, 1, 2, 3}
    for b in range(40):
        kind = CORRUPTIONS[int(s.kind[b])]
        if kind == "none":
            assert torch.equal(s.image[b], x[b]) and s.level[b] == 0
        elif kind == "sp":
            assert 0.1 <= s.level[b] <= 0.2 and ((s.image[b] == 0) | (s.image[b] == 1)).any()
        elif kind == "gauss":
            assert 20 <= s.level[b] <= 30 and (s.image[b] - 0.5).std() * 255 > 15
        else:
            assert torch.allclose(s.image[b], x[b], atol=1e-6)  # blur of a constant image


def test_modules_and_codes():
    x = torch.rand(1, 3, 8, 8)
    assert NoCorruption()(x, None) is x
    assert [
        corruption_code(m) for m in (NoCorruption(), GaussianBlur(), SaltAndPepper(), GaussianNoise())
    ] == [
        0,
        1,
        2,
        3,
    ]
    with pytest.raises(ValueError, match="fixed corruption kind"):
        corruption_code(RandomCorruption())


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: SaltAndPepper(1.5), r"noise.p must be in \[0, 1\], got 1.5"),
        (lambda: SaltAndPepper(-0.1), r"noise.p must be in \[0, 1\]"),
        (lambda: GaussianNoise(-1), "noise.sigma must be a finite number >= 0"),
        (lambda: GaussianBlur(-2), "noise.sigma must be a finite number >= 0"),
        (lambda: GaussianBlur(1.0, 4), "kernel_size must be an odd integer >= 1, got 4"),
        (lambda: GaussianBlur(1.0, 0), "kernel_size must be an odd integer >= 1, got 0"),
        (lambda: RandomCorruption(kinds=["fog"]), "noise.kinds must be a non-empty subset"),
        (lambda: salt_and_pepper(torch.rand(3, 8, 8), 0.1), r"\(B, C, H, W\)"),
    ],
)
def test_invalid_parameters_fail_clearly(make, match):
    with pytest.raises(ValueError, match=match) as e:
        make()
    assert "\n" not in str(e.value)
