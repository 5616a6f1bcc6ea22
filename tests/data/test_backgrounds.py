"""Backgrounds: determinism, ranges, compositing exactness, photo folders and their failures."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from selfmodel.background.clutter import FAMILIES
from selfmodel.background.composited import (
    ImageFolderBackground,
    ProceduralBackground,
    SamplePhotoBackground,
    WhiteBackground,
    composite,
    write_sample_photos,
)


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


@pytest.mark.parametrize("family", [*FAMILIES, "mixed"])
def test_procedural_is_deterministic_in_range_and_varied(family):
    bg = ProceduralBackground(family)
    a = bg.sample(_gen(3), 40, 48)
    b = bg.sample(_gen(3), 40, 48)
    c = bg.sample(_gen(4), 40, 48)
    assert a.shape == (3, 40, 48) and a.dtype == torch.float32
    assert torch.equal(a, b)
    assert not torch.equal(a, c)
    assert float(a.min()) >= 0.0 and float(a.max()) <= 1.0
    assert float(a.std()) > 0.01  # clutter, not a flat colour


def test_seed_offset_separates_streams_and_mixed_draws_every_family():
    a = ProceduralBackground("mixed", seed_offset=0).sample(_gen(1), 32, 32)
    b = ProceduralBackground("mixed", seed_offset=1).sample(_gen(1), 32, 32)
    assert not torch.equal(a, b)
    bg = ProceduralBackground(["dark", "lab"])
    drawn = {bg.sample_named(_gen(s), 16, 16)[1] for s in range(40)}
    assert drawn == {"dark", "lab"}


def test_bad_family_and_size_fail_clearly():
    with pytest.raises(ValueError, match="unknown family 'jungle'"):
        ProceduralBackground(["foliage", "jungle"])
    with pytest.raises(ValueError, match="size must be positive"):
        ProceduralBackground().sample(_gen(0), 0, 10)


def test_white_is_white():
    assert torch.equal(WhiteBackground().sample(_gen(0), 5, 6), torch.ones(3, 5, 6))


def test_composite_keeps_every_robot_and_base_pixel():
    g = _gen(0)
    fg = torch.rand(2, 3, 30, 30, generator=g)
    mask = torch.rand(2, 1, 30, 30, generator=g) > 0.7
    bg = torch.stack([ProceduralBackground().sample(g, 30, 30) for _ in range(2)])
    out = composite(fg, mask, bg)
    m = mask.expand_as(fg)
    assert torch.equal(out[m], fg[m])
    assert torch.equal(out[~m], bg[~m])
    single = composite(fg[0], mask[0], bg[0])
    assert torch.equal(single, out[0])
    with pytest.raises(ValueError, match="geometry_mask must have shape"):
        composite(fg, mask[:, :, :10], bg)


def _write(path, arr):
    assert cv2.imwrite(str(path), arr)


def test_image_folder_crops_any_size_and_is_deterministic(tmp_path):
    _write(tmp_path / "wide.png", np.random.default_rng(0).integers(0, 255, (50, 300, 3), dtype=np.uint8))
    _write(tmp_path / "grey.jpg", np.full((120, 80), 77, np.uint8))
    (tmp_path / "notes.txt").write_text("not an image")
    bg = ImageFolderBackground(tmp_path)
    assert len(bg) == 2
    a = bg.sample(_gen(5), 64, 64)
    assert a.shape == (3, 64, 64) and float(a.min()) >= 0.0 and float(a.max()) <= 1.0
    assert torch.equal(a, bg.sample(_gen(5), 64, 64))
    grey_only = ImageFolderBackground(tmp_path, recursive=False)
    samples = [grey_only.sample(_gen(s), 8, 8) for s in range(10)]
    assert any(torch.allclose(s, torch.full_like(s, 77 / 255), atol=2 / 255) for s in samples)


def test_bad_folders_fail_clearly(tmp_path):
    with pytest.raises(FileNotFoundError, match="is not a folder"):
        ImageFolderBackground(tmp_path / "missing")
    with pytest.raises(FileNotFoundError, match="contains no PNG/JPEG"):
        ImageFolderBackground(tmp_path)
    (tmp_path / "broken.png").write_bytes(b"\x89PNG not really")
    with pytest.raises(ValueError, match=r"broken\.png could not be decoded"):
        ImageFolderBackground(tmp_path)
    with pytest.raises(ValueError, match="background.dir is not set"):
        ImageFolderBackground(None)


def test_sample_photos_as_folder(tmp_path):
    write_sample_photos(tmp_path, ["coffee", "camera"])
    folder = ImageFolderBackground(tmp_path)
    direct = SamplePhotoBackground(["camera", "coffee"])
    assert torch.equal(folder.sample(_gen(2), 32, 32), direct.sample(_gen(2), 32, 32))
