"""Adapting the segmenter of recordings to one recording: fine-tuned on the recording's own frames with
pseudo-labels from its confident pixels.

A recording holds one room, one camera and one arm: whatever the network is unsure of in one frame (a dark link
on a dark shelf) it is sure of in others, where the same link crosses the white table or the same shelf is bare.
Self-training turns that into weights for this room. The network's first pass gives, per pixel, the
probability p of arm; pixels with p >= ``high`` are taken as arm, p <= ``low`` as background, the rest are not
used. A copy of the network is trained on these labels for ``steps`` steps of Adam on random batches of the
recording's frames (each with its own background plate, as at inference), with the loss

    L = 1/2 (mean over confident arm pixels of CE) + 1/2 (mean over confident background pixels of CE),

balanced because the arm is a few percent of a frame. BatchNorm keeps its trained statistics (a batch of one
room's frames is no sample of the rooms it was trained on); only the weights move. The adapted copy then
segments the recording again; the network given is left as it was.

With a prior (the self-model's silhouette for each frame), a pixel is a confident label only where the prior
agrees with it (arm inside the prior dilated by ``prior_px``, background outside it), so the self-model
vetoes the first pass's confident mistakes.
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F

from selfmodel.segment.net import SegmenterNet


def confident_labels(prob: torch.Tensor, low: float = 0.1, high: float = 0.9, prior: torch.Tensor | None = None,
                     prior_px: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    """Pseudo-labels from the probability of arm ``prob`` (N, 1, H, W) in [0, 1].

    Returns ``(label, known)``, both (N, 1, H, W): ``label`` 1 where ``prob >= high`` (arm), 0 elsewhere;
    ``known`` 1 where ``prob >= high`` or ``prob <= low``. With ``prior`` (N, 1, H, W) in [0, 1], arm labels
    are kept only inside the prior (> 0.5) dilated by ``prior_px`` and background labels only outside it.

    Example:
        >>> label, known = confident_labels(torch.tensor([0.05, 0.5, 0.95]).reshape(1, 1, 1, 3))
        >>> label.flatten().tolist(), known.flatten().tolist()
        ([0.0, 0.0, 1.0], [1.0, 0.0, 1.0])
    """
    if not 0.0 <= low < high <= 1.0:
        raise ValueError(f"confident labels need 0 <= low < high <= 1, got low={low}, high={high}")
    arm = prob >= high
    background = prob <= low
    if prior is not None:
        if prior.shape != prob.shape:
            raise ValueError(f"the prior {tuple(prior.shape)} must match the probabilities {tuple(prob.shape)}")
        inside = prior > 0.5
        if prior_px:
            inside = F.max_pool2d(inside.float(), 2 * prior_px + 1, stride=1, padding=prior_px) > 0.5
        arm = arm & inside
        background = background & ~inside
    return arm.to(prob.dtype), (arm | background).to(prob.dtype)


def balanced_pseudo_label_loss(logits: torch.Tensor, label: torch.Tensor, known: torch.Tensor) -> torch.Tensor:
    """Cross-entropy over the ``known`` pixels, half from the arm labels and half from the background ones
    (either half 0 where a batch has no such pixel). logits (B, 2, H, W); label, known (B, 1, H, W) in {0, 1}."""
    ce = F.cross_entropy(logits, label[:, 0].long(), reduction="none")[:, None]
    loss = logits.new_zeros(())
    for part in (known * label, known * (1 - label)):
        count = part.sum()
        if count > 0:
            loss = loss + 0.5 * (ce * part).sum() / count
    return loss


def adapt_to_recording(net: SegmenterNet, images: torch.Tensor, plates: torch.Tensor, label: torch.Tensor,
                       known: torch.Tensor, prior: torch.Tensor | None = None, steps: int = 60, batch: int = 8,
                       lr: float = 3e-4, seed: int = 0) -> SegmenterNet:
    """A copy of ``net`` (a recording-cue :class:`SegmenterNet`) fine-tuned on one recording's pseudo-labels
    (see the module docstring).

    Args:
        images: (N, 3, H, W) in [0, 1], the recording's frames; plates: (N, 4, H, W), each frame's plate and
            support; label, known: (N, 1, H, W) from :func:`confident_labels`; prior: (N, 1, H, W) or None, as
            the network reads it.
        steps: Adam steps (>= 1); batch: frames per step; lr: Adam's learning rate; seed: the batches' draw.
    Returns:
        the adapted copy, in eval mode.
    """
    for name, value in (("steps", steps), ("batch", batch)):
        if isinstance(value, bool) or int(value) != value or value < 1:
            raise ValueError(f"segment.adapt_{name} must be an integer >= 1, got {value!r}")
    n = len(images)
    for name, t in (("plates", plates), ("label", label), ("known", known), ("prior", prior)):
        if t is not None and len(t) != n:
            raise ValueError(f"{name} has {len(t)} frames, the recording {n}")
    tuned = copy.deepcopy(net).eval()  # eval: BatchNorm keeps its statistics, only the weights train
    optimiser = torch.optim.Adam(tuned.parameters(), lr=lr)
    generator = torch.Generator().manual_seed(seed)
    with torch.enable_grad():
        for _ in range(int(steps)):
            idx = torch.randperm(n, generator=generator)[: int(batch)]
            logits = tuned(images[idx], plates[idx], None if prior is None else prior[idx])
            loss = balanced_pseudo_label_loss(logits, label[idx], known[idx])
            if not loss.requires_grad:
                continue  # no confident pixel in this batch
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
    return tuned.eval()


__all__ = ["adapt_to_recording", "balanced_pseudo_label_loss", "confident_labels"]
