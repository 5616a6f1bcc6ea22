"""The pipeline's masks of training frames, kept by sample index so that no frame is segmented twice."""

from __future__ import annotations

import torch


class MaskMemo:
    """Masks a frozen pipeline made for epoch-0 training frames, by sample index.

    A training frame (index i, epoch 0) is the same image whenever it is made (see
    ``selfmodel.data.dataset``), so the pipeline's mask of it is too. Kept here, it is not recomputed when the
    frame comes again (every epoch with ``data.fresh_each_epoch=false``) or when scoring builds the
    nearest-neighbour baseline from every training mask. Only binary masks are kept (as bool); a soft mask
    (a pipeline being trained) is never kept. The memo knows frames only by index, so it belongs to one
    training set: :class:`~selfmodel.ffksm.module.FFKSMModule` clears it at the start of every fit.
    """

    def __init__(self) -> None:
        self._masks: dict[int, torch.Tensor] = {}
        self._any_epoch: set[int] = set()  # frames put by :meth:`put`: their masks serve every epoch

    def __len__(self) -> int:
        return len(self._masks)

    def __contains__(self, index: int) -> bool:
        return index in self._masks

    def clear(self) -> None:
        self._masks.clear()
        self._any_epoch.clear()

    def put(self, index: int, mask: torch.Tensor) -> None:
        """Keep ``mask`` (1, H, W), binary, as frame ``index``'s (a mask made outside training: a recording's,
        segmented as a whole before the first step); it then serves every epoch (the arm's pose is the
        frame's, whatever corruption that epoch draws)."""
        self._masks[int(index)] = mask.detach().bool().cpu().clone()
        self._any_epoch.add(int(index))

    def first(self, n: int) -> torch.Tensor | None:
        """The masks (n, 1, H, W) bool of frames 0 .. n-1 when the memo holds every one of them, else None."""
        if n < 1 or any(i not in self._masks for i in range(n)):
            return None
        return torch.stack([self._masks[i] for i in range(n)])

    def masks(self, batch: dict, pipeline) -> torch.Tensor:
        """The pipeline's masks (B, 1, H, W) for ``batch``, from the memo where it has them.

        ``batch`` needs ``image`` and, to use the memo, ``index`` and ``epoch`` (B,) from the training split;
        ``reference`` is passed on when present. ``pipeline(image, reference)`` makes the missing masks.
        """
        image, ref = batch["image"], batch.get("reference")
        if "index" not in batch or "epoch" not in batch:
            return pipeline(image, ref)
        index = [int(i) for i in batch["index"]]
        epoch = [int(e) for e in batch["epoch"]]
        todo = [k for k, (i, e) in enumerate(zip(index, epoch, strict=True))
                if i not in self._masks or (e != 0 and i not in self._any_epoch)]
        if len(todo) == len(index):
            made = pipeline(image, ref)
            self._keep(index, epoch, range(len(index)), made)
            return made
        out = torch.empty((len(index), 1, *image.shape[-2:]), dtype=image.dtype, device=image.device)
        missing = set(todo)
        done = [k for k in range(len(index)) if k not in missing]
        out[done] = torch.stack([self._masks[index[k]] for k in done]).to(out)
        if todo:
            made = pipeline(image[todo], None if ref is None else ref[todo])
            out[todo] = made.to(out)
            self._keep(index, epoch, todo, made)
        return out

    def _keep(self, index: list[int], epoch: list[int], positions, made: torch.Tensor) -> None:
        if made.requires_grad or not bool(((made == 0) | (made == 1)).all()):
            return
        kept = made.detach().bool().cpu()
        for row, k in enumerate(positions):
            if epoch[k] == 0:
                self._masks[index[k]] = kept[row].clone()  # not a view: the batch's storage is freed
