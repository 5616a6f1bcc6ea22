"""A project data module as the ``LightningDataModule`` that ``Trainer.fit`` takes.

The data modules (:mod:`selfmodel.data`) are plain classes, so scoring (``evaluate.py``) needs no Lightning
(importing it is a third of the command's start-up). Training wraps one in :class:`TrainingData`:
the loaders and hooks Lightning calls go to the wrapped module, and so does any other attribute, so a
LightningModule's hook sees ``self.trainer.datamodule`` as the project's module (``static_in_mask``,
``virtual_frame()``, ...).
"""

from __future__ import annotations

from typing import Any

import lightning as L
from torch.utils.data import DataLoader


class TrainingData(L.LightningDataModule):
    """``frames`` (a :class:`~selfmodel.data.frame_module.FrameDataModule`, or anything with ``setup`` and the
    three loaders) for ``Trainer.fit(module, datamodule=TrainingData(frames))``.

    Example:
        >>> from selfmodel.data.sim import SimDataModule
        >>> dm = TrainingData(SimDataModule(resolution=16, n_train=4, n_val=2, n_test=2))
        >>> dm.resolution  # an attribute of the wrapped module
        16
    """

    def __init__(self, frames: Any) -> None:
        super().__init__()
        self.frames = frames

    def __getattr__(self, name: str) -> Any:
        if name == "frames":  # not set yet (while unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.frames, name)

    def prepare_data(self) -> None:
        self.frames.prepare_data()

    def setup(self, stage: str | None = None) -> None:
        self.frames.setup(stage)

    def train_dataloader(self) -> DataLoader:
        return self.frames.train_dataloader()

    def val_dataloader(self) -> DataLoader:
        return self.frames.val_dataloader()

    def test_dataloader(self) -> DataLoader:
        return self.frames.test_dataloader()
