import pytest
import torch

from selfmodel.metrics.image import boundary_f1, mask_boundary, mask_scores, psnr, ssim
from selfmodel.segment.color import color_threshold_mask


def _square(off=0, size=32):
    m = torch.zeros(1, 1, size, size)
    m[..., 8 + off : 20 + off, 8:20] = 1
    return m


def test_psnr_ssim_known_values():
    x = torch.full((2, 3, 16, 16), 0.5)
    y = x + 0.1
    assert torch.allclose(psnr(y, x), torch.full((2,), 20.0), atol=1e-4)
    assert torch.allclose(ssim(x, x), torch.ones(2), atol=1e-6)


def test_boundary_f1_and_tolerance():
    m = _square()
    assert mask_boundary(m).sum() == 4 * 12 - 4
    assert torch.allclose(boundary_f1(m, m, 0), torch.ones(1))
    shifted = _square(off=1)
    assert boundary_f1(shifted, m, 0) < 0.7
    assert torch.allclose(boundary_f1(shifted, m, 1), torch.ones(1))
    assert boundary_f1(torch.zeros_like(m), m, 2) == 0
    assert boundary_f1(torch.zeros_like(m), torch.zeros_like(m), 2) == 1
    with pytest.raises(ValueError, match="tolerance must be an integer >= 0"):
        boundary_f1(m, m, -1)


def test_mask_scores_of_the_colour_threshold():
    m = _square()
    img = torch.where(m.bool().expand(1, 3, -1, -1), torch.tensor(0.05), torch.tensor(1.0))
    s = mask_scores(color_threshold_mask(img), m)
    assert s["iou"] == 1 and s["f1"] == 1 and s["boundary_f1"] == 1
    img2 = img.clone()
    img2[..., 0:4, 0:4] = 0.0  # a dark blob outside the robot
    assert mask_scores(color_threshold_mask(img2), m)["iou"] < 1
