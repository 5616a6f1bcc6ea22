"""Reading a labelled folder with several decoding threads: the same arrays, and the first bad frame's error."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from selfmodel.data.labelled import read_labelled, write_labelled


def _folder(tmp_path: Path, n: int = 12) -> Path:
    rng = np.random.default_rng(3)
    frames = rng.integers(0, 256, (n, 16, 16, 3), dtype=np.uint8)
    masks = rng.random((n, 16, 16)) > 0.7
    q = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
    return write_labelled(tmp_path / "set", frames, masks, q, ["a", "b"] * (n // 2))


@pytest.mark.parametrize("threads", [1, 3, 8])
def test_threads_read_the_same_arrays_in_index_order(tmp_path: Path, threads: int) -> None:
    folder = _folder(tmp_path)
    one, many = read_labelled(folder, threads=1), read_labelled(folder, threads=threads)
    assert np.array_equal(one.frames, many.frames) and np.array_equal(one.masks, many.masks)
    assert np.array_equal(one.q, many.q) and one.families == many.families
    # the known answer: frame 5 as written
    assert np.array_equal(many.frames[5], cv2.cvtColor(cv2.imread(str(folder / "frames" / "000005.png")),
                                                       cv2.COLOR_BGR2RGB))


def test_the_first_bad_frame_in_index_order_is_named(tmp_path: Path) -> None:
    folder = _folder(tmp_path)
    cv2.imwrite(str(folder / "frames" / "000004.png"), np.zeros((10, 10, 3), np.uint8))  # wrong size, and
    (folder / "masks" / "000004.png").unlink()  # its mask missing: the frame's error comes first, as read alone
    (folder / "masks" / "000009.png").unlink()  # a later bad frame is not the one reported
    for threads in (1, 4):
        with pytest.raises(ValueError, match=r"frames/000004\.png: 10x10, the first frame is 16x16"):
            read_labelled(folder, threads=threads)
