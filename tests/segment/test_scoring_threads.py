"""``model.evaluation.num_threads``: the learned segmenter scores at that torch thread count, with the same scores and
pictures as at one thread, and the run's own count is restored afterwards."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from torch import nn

from selfmodel.segment.evaluate import evaluate_segmenter, scoring_threads_setting
from selfmodel.segment.inference import torch_threads
from selfmodel.segment.learned import DEFAULT_CHECKPOINT, load_segmenter_net
from tests.segment.synthetic import synthetic_arm


class _Trained(nn.Module):
    """A trained segmenter as the runner hands it over (a module holding ``net``), recording the thread count
    its network was called at."""

    def __init__(self) -> None:
        super().__init__()
        self.net = load_segmenter_net(DEFAULT_CHECKPOINT)
        self.seen: list[int] = []

    def forward(self, image: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        self.seen.append(torch.get_num_threads())
        return (self.net(image).argmax(1, keepdim=True)).float()


class _Data:
    eval_batch_size, seed = 8, 0

    def __init__(self) -> None:
        image, mask, _ = synthetic_arm(24, size=40)
        self._batches = [{"image": image[i : i + 8], "mask": mask[i : i + 8]} for i in range(0, 24, 8)]

    def test_dataloader(self) -> list[dict]:
        return self._batches


def _cfg(threads, fold: bool = True) -> object:
    return OmegaConf.create({"model": {"evaluation": {"num_threads": threads, "fold_batchnorm": fold}},
                             "denoise": None})


def test_the_scores_and_pictures_do_not_depend_on_the_thread_count(tmp_path: Path) -> None:
    torch.set_num_threads(1)
    runs = {}
    for n in (1, 2, 3):
        out = tmp_path / str(n)
        runs[n] = (evaluate_segmenter(_Trained(), _Data(), out, _cfg(n)), (out / "segmentation_test.png").read_bytes(),
                   (out / "segmentation.csv").read_text())
        assert torch.get_num_threads() == 1  # the run's count is back
    assert runs[1] == runs[2] == runs[3]
    assert 0 < runs[1][0]["test/iou"] <= 1


def test_the_network_runs_at_the_scoring_thread_count(tmp_path: Path) -> None:
    torch.set_num_threads(1)
    model = _Trained()
    evaluate_segmenter(model, _Data(), tmp_path, _cfg(2, fold=False))  # the module itself: it records the count
    assert model.seen == [2, 2, 2]
    evaluate_segmenter(model, _Data(), tmp_path / "run", _cfg(None, fold=False))  # null: the run's own count
    assert model.seen[3:] == [1, 1, 1] and torch.get_num_threads() == 1


def test_torch_threads_restores_after_an_error() -> None:
    before = torch.get_num_threads()
    with pytest.raises(RuntimeError), torch_threads(before + 1):
        raise RuntimeError("boom")
    assert torch.get_num_threads() == before


@pytest.mark.parametrize("bad", [0, -1, 1.5, "two", True])
def test_a_bad_thread_count_is_refused_naming_the_key(bad) -> None:
    with pytest.raises(ValueError, match=r"^model.evaluation.num_threads must be an integer >= 1, all or null"):
        scoring_threads_setting({"num_threads": bad})
    assert scoring_threads_setting({}) is None and scoring_threads_setting({"num_threads": 2}) == 2
    # all: every CPU this process may run on
    assert scoring_threads_setting({"num_threads": "all"}) == len(os.sched_getaffinity(0))
