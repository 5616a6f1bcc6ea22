"""``segment=learned``: the trained segmenter loaded from a checkpoint, as a plain nn.Module.

``LearnedSegmenter(ckpt_path)`` rebuilds the network from the hyperparameters the checkpoint holds, so it
needs nothing but the file written by ``python train.py model=segmenter``.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from torch import nn

from selfmodel.atomic import atomic_write
from selfmodel.checkpoints import CHECKPOINT_KEY
from selfmodel.segment.module import NET_KEYS, net_kwargs
from selfmodel.segment.net import SegmenterNet, logits_to_mask

# ``segment.ckpt_path=default``: the segmenter shipped with the package (trained by
# ``python train.py model=segmenter``, then ``python -m selfmodel.segment.learned export RUN/checkpoints/last.ckpt``).
DEFAULT_CHECKPOINT = Path(__file__).with_name("weights") / "segmenter.ckpt"


def resolve_checkpoint(ckpt_path: str | os.PathLike) -> Path:
    return DEFAULT_CHECKPOINT if str(ckpt_path) == "default" else Path(ckpt_path).expanduser()


def export_segmenter(ckpt_path: str | os.PathLike, out: str | os.PathLike = DEFAULT_CHECKPOINT) -> Path:
    """Write a minimal copy of a segmenter checkpoint (kind, config, hyper-parameters, network weights)."""
    load_segmenter_net(ckpt_path)  # refuses anything that is not a segmenter checkpoint
    ckpt = torch.load(resolve_checkpoint(ckpt_path), map_location="cpu", weights_only=False)
    slim = {
        CHECKPOINT_KEY: ckpt.get(CHECKPOINT_KEY),
        "hyper_parameters": ckpt["hyper_parameters"],
        "state_dict": {k: v for k, v in ckpt["state_dict"].items() if k.startswith("net.")},
    }
    return atomic_write(out, lambda f: torch.save(slim, f))


def load_segmenter_net(ckpt_path: str | os.PathLike) -> SegmenterNet:
    """The :class:`SegmenterNet` of a segmenter checkpoint, weights loaded, in eval mode.

    Raises:
        FileNotFoundError: no file at ``ckpt_path``.
        ValueError: the file is not a readable checkpoint, or holds another model.
    """
    path = resolve_checkpoint(ckpt_path)
    if not path.is_file():
        raise FileNotFoundError(
            f"segment.ckpt_path {path} does not exist (train one: python train.py model=segmenter)"
        )
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # noqa: BLE001 - any unpickling failure means the same to the user
        raise ValueError(
            f"segment.ckpt_path {path} is not a readable checkpoint ({type(err).__name__})"
        ) from err
    if not isinstance(ckpt, dict):
        raise ValueError(f"segment.ckpt_path {path} is not a Lightning checkpoint")
    meta = ckpt.get(CHECKPOINT_KEY)
    if isinstance(meta, dict) and meta.get("kind") not in (None, "segmenter"):
        raise ValueError(f"segment.ckpt_path {path} holds a '{meta['kind']}' model, not a segmenter")
    hparams = ckpt.get("hyper_parameters") or {}
    state = ckpt.get("state_dict") or {}
    net_state = {k[len("net.") :]: v for k, v in state.items() if k.startswith("net.")}
    if not all(k in hparams for k in NET_KEYS) or not net_state:
        raise ValueError(
            f"segment.ckpt_path {path} is not a segmenter checkpoint (no segmenter network inside)"
        )
    net = SegmenterNet(**net_kwargs(hparams))
    try:
        net.load_state_dict(net_state)
    except RuntimeError as err:
        raise ValueError(
            f"segment.ckpt_path {path}: weights do not fit the segmenter network ({err})"
        ) from err
    return net.eval()


class LearnedSegmenter(nn.Module):
    """A trained segmenter: ``forward(image, reference=None) -> (B, 1, H, W)`` mask in {0, 1}.

    Args:
        ckpt_path: checkpoint written by ``python train.py model=segmenter``.
    """

    def __init__(self, ckpt_path: str | os.PathLike) -> None:
        super().__init__()
        self.ckpt_path = str(ckpt_path)
        self.net = load_segmenter_net(ckpt_path)
        for p in self.net.parameters():
            p.requires_grad_(False)

    @property
    def uses_reference(self) -> bool:
        return self.net.motion != "none"

    def train(self, mode: bool = True) -> LearnedSegmenter:
        # inference only: keep BatchNorm on its running statistics even inside a training loop
        super().train(mode)
        self.net.eval()
        return self

    @torch.no_grad()
    def forward(self, image: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        """Mask (B, 1, H, W) for image (B, 3, H, W) in [0, 1]; ``reference`` is required with a motion cue."""
        return logits_to_mask(self.net(image, reference))


if __name__ == "__main__":
    import sys

    if len(sys.argv) not in (3, 4) or sys.argv[1] != "export":
        sys.exit("usage: python -m selfmodel.segment.learned export CKPT [OUT]")
    print(export_segmenter(*sys.argv[2:]))
