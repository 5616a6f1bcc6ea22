"""``segment=learned``: the trained segmenter loaded from a checkpoint, as a plain nn.Module.

``LearnedSegmenter(ckpt_path)`` rebuilds the network from the hyperparameters the checkpoint holds, so it
needs nothing but the file written by ``python train.py model=segmenter``. It is also what
``evaluate.py model=segmenter ckpt_path=...`` scores (:func:`segmenter_from_checkpoint`): the network alone,
without the LightningModule that trained it, so scoring imports neither Lightning nor torchmetrics.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from torch import nn

from selfmodel.atomic import atomic_write
from selfmodel.checkpoints import CHECKPOINT_KEY, hparam_mismatch_message
from selfmodel.segment.net import NET_KEYS, OPTIONAL_NET_KEYS, SegmenterNet, logits_to_mask, net_kwargs

# ``segment.ckpt_path=default``: the segmenter shipped with the package (trained by
# ``python train.py model=segmenter``, then ``python -m selfmodel.segment.learned export RUN/checkpoints/last.ckpt``).
DEFAULT_CHECKPOINT = Path(__file__).with_name("weights") / "segmenter.ckpt"

# Every setting of ``model.module`` (the parameters of SegmenterModule, which trains the network; a test holds
# the two equal), so that evaluate.py refuses an unknown key without importing the training module.
SEGMENTER_SETTINGS = (*NET_KEYS, *OPTIONAL_NET_KEYS, "lr", "lr_final", "decay_steps", "robot_weight",
                      "dice_weight", "lovasz_weight", "weight_decay")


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


def segmenter_from_checkpoint(cfg, trained: dict) -> LearnedSegmenter:
    """What ``evaluate.py model=segmenter ckpt_path=PATH`` scores: the checkpoint's network as a
    :class:`LearnedSegmenter` (the model kind's ``scorer``, :mod:`selfmodel.model_kinds`).

    ``cfg.model.module`` is checked against the checkpoint: every key must be a segmenter setting, and each
    network setting it gives (``width``, ``depth``, ...) must be the checkpoint's (one line naming the override
    that matches it); the training settings (``lr``, the loss weights) are not used to score.

    Raises:
        ValueError: an unknown key, a network that differs from the checkpoint's, or a motion cue without
            ``data.motion_cue=true``.
    """
    node = dict(cfg.model.get("module") or {})
    unknown = [k for k in node if k not in SEGMENTER_SETTINGS and not (k.startswith("_") and k.endswith("_"))]
    if unknown:
        raise ValueError(f"model.module.{unknown[0]} is not a setting of the segmenter; allowed: "
                         f"{', '.join(SEGMENTER_SETTINGS)}")
    saved = {**OPTIONAL_NET_KEYS, **trained.get("hyper_parameters", {})}
    given = [k for k in (*NET_KEYS, *OPTIONAL_NET_KEYS) if k in node]
    message = hparam_mismatch_message(cfg.get("ckpt_path"), saved, node, given)
    if message:
        raise ValueError(message)
    segmenter = LearnedSegmenter(cfg.ckpt_path)
    if segmenter.uses_reference and not cfg.data.get("motion_cue", False):
        raise ValueError("model.motion_cue needs reference frames: set data.motion_cue=true")
    return segmenter


if __name__ == "__main__":
    import sys

    if len(sys.argv) not in (3, 4) or sys.argv[1] != "export":
        sys.exit("usage: python -m selfmodel.segment.learned export CKPT [OUT]")
    print(export_segmenter(*sys.argv[2:]))
