import torch

from selfmodel.ffksm.memo import MaskMemo


class CountingThreshold:
    """A pipeline whose answer is known (pixels below 0.5) and which counts the images it is given."""

    def __init__(self) -> None:
        self.seen = 0

    def __call__(self, image, reference=None):
        self.seen += len(image)
        return (image[:, :1] < 0.5).float()


def _batch(index, epoch, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {"image": torch.rand(len(index), 3, 6, 6, generator=g), "index": torch.tensor(index),
            "epoch": torch.tensor(epoch)}


def test_epoch_zero_masks_are_made_once_and_returned_unchanged():
    memo, pipe = MaskMemo(), CountingThreshold()
    first = _batch([3, 1, 4], [0, 0, 0])
    expected = (first["image"][:, :1] < 0.5).float()
    assert torch.equal(memo.masks(first, pipe), expected)
    assert pipe.seen == 3 and len(memo) == 3
    # The same frames again (in another order, beside a new one): only the new one is segmented.
    again = {"image": torch.cat([first["image"][[2, 0]], torch.rand(1, 3, 6, 6)]),
             "index": torch.tensor([4, 3, 9]), "epoch": torch.tensor([0, 0, 0])}
    out = memo.masks(again, pipe)
    assert pipe.seen == 4 and len(memo) == 4
    assert torch.equal(out[:2], expected[[2, 0]])
    assert torch.equal(out[2:], (again["image"][2:, :1] < 0.5).float())


def test_later_epochs_and_soft_masks_are_never_kept():
    memo, pipe = MaskMemo(), CountingThreshold()
    memo.masks(_batch([0, 1], [1, 2]), pipe)  # fresh frames of later epochs differ from epoch 0's
    assert len(memo) == 0

    def soft(image, reference=None):
        return image[:, :1]

    memo.masks(_batch([0, 1], [0, 0]), soft)
    assert len(memo) == 0
    assert 0 not in memo


def test_a_batch_without_indices_goes_straight_to_the_pipeline():
    memo, pipe = MaskMemo(), CountingThreshold()
    batch = _batch([0, 1], [0, 0])
    del batch["index"]
    memo.masks(batch, pipe)
    memo.masks(batch, pipe)
    assert pipe.seen == 4 and len(memo) == 0
