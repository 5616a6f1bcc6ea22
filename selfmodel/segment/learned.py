"""``segment=learned``: the trained segmenter loaded from a checkpoint, as a plain nn.Module.

``LearnedSegmenter(ckpt_path)`` rebuilds the network from the hyperparameters the checkpoint holds, so it
needs nothing but the file written by ``python train.py model=segmenter``. The same network
(:class:`TrainedSegmenter`) is what ``evaluate.py model=segmenter ckpt_path=...`` scores
(:func:`segmenter_from_checkpoint`): without the LightningModule that trained it, so scoring imports neither
Lightning nor torchmetrics.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from omegaconf import DictConfig
from torch import nn

from selfmodel.base.atomic import atomic_write
from selfmodel.segment.net import NET_KEYS, OPTIONAL_NET_KEYS, SegmenterNet, logits_to_mask, net_kwargs
from selfmodel.training.checkpoints import CHECKPOINT_KEY, hparam_mismatch_message

# ``segment.ckpt_path=default``: the segmenter shipped with the package (trained by
# ``python train.py model=segmenter``, then ``python -m selfmodel.segment.learned export RUN/checkpoints/last.ckpt``).
DEFAULT_CHECKPOINT = Path(__file__).with_name("weights") / "segmenter.ckpt"

# Every setting of ``model.module`` (the parameters of SegmenterModule, which trains the network; a test holds
# the two equal), so that evaluate.py refuses an unknown key without importing the training module.
SEGMENTER_TARGET = "selfmodel.segment.module.SegmenterModule"
SEGMENTER_SETTINGS = (*NET_KEYS, *OPTIONAL_NET_KEYS, "lr", "lr_final", "decay_steps", "robot_weight",
                      "dice_weight", "lovasz_weight", "weight_decay", "prior_share")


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


def segmenter_net_from(ckpt: dict, where: str) -> SegmenterNet:
    """The :class:`SegmenterNet` of a loaded segmenter checkpoint (``torch.load``'s dict), weights loaded, in
    eval mode; ``where`` names the file in the errors (``"ckpt_path PATH"``).

    Raises:
        ValueError: the checkpoint holds another model, or no segmenter network, or weights that do not fit it.
    """
    if not isinstance(ckpt, dict):
        raise ValueError(f"{where} is not a Lightning checkpoint")
    meta = ckpt.get(CHECKPOINT_KEY)
    if isinstance(meta, dict) and meta.get("kind") not in (None, "segmenter"):
        raise ValueError(f"{where} holds a '{meta['kind']}' model, not a segmenter")
    hparams = ckpt.get("hyper_parameters") or {}
    state = ckpt.get("state_dict") or {}
    net_state = {k[len("net.") :]: v for k, v in state.items() if k.startswith("net.")}
    if not all(k in hparams for k in NET_KEYS) or not net_state:
        raise ValueError(f"{where} is not a segmenter checkpoint (no segmenter network inside)")
    net = SegmenterNet(**net_kwargs(hparams))
    try:
        net.load_state_dict(net_state)
    except RuntimeError as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ValueError(f"{where}: weights do not fit the segmenter network ({first})") from err
    return net.eval()


def load_segmenter_net(ckpt_path: str | os.PathLike, key: str = "segment.ckpt_path") -> SegmenterNet:
    """The :class:`SegmenterNet` of the segmenter checkpoint at ``ckpt_path``, weights loaded, in eval mode
    (``key``: the setting that named it, for the error messages).

    Raises:
        FileNotFoundError: no file at ``ckpt_path``.
        ValueError: the file is not a readable checkpoint, or holds another model.
    """
    path = resolve_checkpoint(ckpt_path)
    if not path.is_file():
        raise FileNotFoundError(
            f"{key} {path} does not exist (train one: python train.py model=segmenter)"
        )
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # noqa: BLE001 - any unpickling failure means the same to the user
        raise ValueError(
            f"{key} {path} is not a readable checkpoint ({type(err).__name__})"
        ) from err
    return segmenter_net_from(ckpt, f"{key} {path}")


class TrainedSegmenter(nn.Module):
    """A trained :class:`SegmenterNet` as a segmenter: ``forward(image, reference=None) -> (B, 1, H, W)`` mask in
    {0, 1}; inference only (its weights take no gradient, BatchNorm stays on its running statistics).

    Example:
        >>> seg = TrainedSegmenter(SegmenterNet(pe_bands=2, width=4))
        >>> seg(torch.rand(2, 3, 16, 16)).shape
        torch.Size([2, 1, 16, 16])
    """

    def __init__(self, net: SegmenterNet) -> None:
        super().__init__()
        self.net = net.eval()
        for p in self.net.parameters():
            p.requires_grad_(False)

    @property
    def uses_reference(self) -> bool:
        return self.net.motion in ("diff", "both")  # a reference frame (the recording cue makes its own plate)

    def train(self, mode: bool = True) -> TrainedSegmenter:
        # inference only: keep BatchNorm on its running statistics even inside a training loop
        super().train(mode)
        self.net.eval()
        return self

    @torch.no_grad()
    def forward(self, image: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        """Mask (B, 1, H, W) for image (B, 3, H, W) in [0, 1]; ``reference`` is required with a motion cue."""
        return logits_to_mask(self.net(image, reference))


class LearnedSegmenter(TrainedSegmenter):
    """``segment=learned``: the segmenter of a checkpoint file (see :class:`TrainedSegmenter`).

    Args:
        ckpt_path: checkpoint written by ``python train.py model=segmenter`` (``default``: the shipped one).
        key: the setting that named it (error messages name it).
    """

    def __init__(self, ckpt_path: str | os.PathLike, key: str = "segment.ckpt_path") -> None:
        super().__init__(load_segmenter_net(ckpt_path, key))
        self.ckpt_path = str(ckpt_path)


def check_against_checkpoint(cfg: DictConfig, trained: dict) -> None:
    """Refuse, in one line, a ``cfg.model.module`` that does not fit the segmenter checkpoint ``trained``:
    another ``_target_``, a key that is not a segmenter setting, or a network setting it gives (``width``,
    ``depth``, ...) that differs from the checkpoint's (the message names the override that matches it). The
    training settings (``lr``, the loss weights) are not compared: they do not change the network."""
    node = dict(cfg.model.get("module") or {})
    target = node.get("_target_", SEGMENTER_TARGET)
    if target != SEGMENTER_TARGET:
        raise ValueError(f"model.module._target_ must be {SEGMENTER_TARGET} for model=segmenter, got {target}")
    unknown = [k for k in node if k not in SEGMENTER_SETTINGS and not (k.startswith("_") and k.endswith("_"))]
    if unknown:
        raise ValueError(f"model.module.{unknown[0]} is not a setting of the segmenter; allowed: "
                         f"{', '.join(SEGMENTER_SETTINGS)}")
    saved = {**OPTIONAL_NET_KEYS, **trained.get("hyper_parameters", {})}
    given = [k for k in (*NET_KEYS, *OPTIONAL_NET_KEYS) if k in node]
    message = hparam_mismatch_message(cfg.get("ckpt_path"), saved, node, given)
    if message:
        raise ValueError(message)


def segmenter_from_checkpoint(cfg: DictConfig, trained: dict) -> TrainedSegmenter:
    """What ``evaluate.py model=segmenter ckpt_path=PATH`` scores: the checkpoint's network as a
    :class:`TrainedSegmenter` (the model kind's ``scorer``, :mod:`selfmodel.model_kinds`), after
    :func:`check_against_checkpoint`.

    Raises:
        ValueError: a ``model.module`` that does not fit the checkpoint, or a motion cue without
            ``data.motion_cue=true``.
    """
    check_against_checkpoint(cfg, trained)
    segmenter = TrainedSegmenter(segmenter_net_from(trained, f"ckpt_path {cfg.get('ckpt_path')}"))
    if segmenter.uses_reference and not cfg.data.get("motion_cue", False):
        raise ValueError("model.motion_cue needs reference frames: set data.motion_cue=true")
    return segmenter


if __name__ == "__main__":
    import sys

    if len(sys.argv) not in (3, 4) or sys.argv[1] != "export":
        sys.exit("usage: python -m selfmodel.segment.learned export CKPT [OUT]")
    print(export_segmenter(*sys.argv[2:]))
