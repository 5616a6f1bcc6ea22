"""Values each within its range but impossible together, found before any work.

The image operations of a run (the corruption ``noise``, the denoisers ``denoise`` and
``model.evaluation.denoise``, the segmenter ``segment``, the corruptions of the segmenter's held-out grid) are
built dry by the config check (:func:`selfmodel.config.values.check_values`); :func:`check_image_fit` runs each
once on images of the configured size (``data.resolution``), so a kernel, patch or search window that does not fit
the image is refused now, in one line naming the keys, instead of after the renders (``data.resolution=8
noise=blur noise.sigma=3``: a 19-pixel blur kernel on 8-pixel images). Whatever an operation refuses on such an
image is refused here, so a new operation with a size limit is covered with no entry anywhere.

Example:
    >>> check_image_fit({"data": {"resolution": 16}}, {})  # nothing built: nothing to run
"""

from __future__ import annotations

from typing import Any

import torch

from selfmodel.config.values import ConfigError, value_at, with_keys

#: the keys of built objects that take an image batch, and how each is called
IMAGE_STAGES = ("noise", "denoise", "model.evaluation.denoise", "segment")
GRID_CORRUPTIONS = "model.evaluation.grid.corruptions."


def _run(key: str, stage: Any, images: torch.Tensor) -> None:
    if key == "noise" or key.startswith(GRID_CORRUPTIONS):
        stage(images, generator=torch.Generator().manual_seed(0))
    else:
        stage(images)


def check_image_fit(tree: dict, built: dict[str, Any]) -> None:
    """Run every built image operation of ``built`` (full key -> object, from ``check_values``) once on two
    images of ``data.resolution`` (skipped where the size comes from a file: ``null``).

    Raises:
        ConfigError: ``KEY does not fit data.resolution=R: <the operation's words, keys named>; raise
        data.resolution or lower KEY's sizes``.
    """
    resolution = value_at(tree, "data.resolution")
    if not isinstance(resolution, int) or isinstance(resolution, bool):
        return
    images = torch.rand(2, 3, resolution, resolution, generator=torch.Generator().manual_seed(0))
    for key, stage in built.items():
        if not (key in IMAGE_STAGES or key.startswith(GRID_CORRUPTIONS)) or not callable(stage):
            continue
        try:
            with torch.no_grad():
                _run(key, stage, images)
        except (ValueError, RuntimeError) as err:
            first = (str(err).strip().splitlines() or [type(err).__name__])[0]
            node = value_at(tree, key) or {}
            raise ConfigError(f"{key} does not fit data.resolution={resolution}: {with_keys(key, node, first)}; "
                              f"raise data.resolution or lower {key}'s sizes") from None
