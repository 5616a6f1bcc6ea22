"""The segmenter's network in inference form: the same logits as :class:`SegmenterNet` in eval mode, cheaper.

Scoring a folder of 2,000 frames is almost all convolution arithmetic (docs/segmenter.md, "Scoring speed").
Three rewrites cut it without changing what the network computes (only the order of float additions):

- **BatchNorm folded into the convolution before it.** In eval mode BatchNorm is ``y = s (x - mu) + beta``
  per channel with ``s = gamma / sqrt(var + eps)``, an affine map, so ``BN(conv(x, W)) = conv(x, s W) + (beta -
  s mu)``: one pass over the activations instead of two (:func:`fold_batchnorm`).
- **The positional encoding's share of the first convolution, once per image size.** The first convolution
  sees [image, gamma(x, y), motion cue]; convolution is linear in its input, so it is ``conv(image-like
  channels) + conv(gamma)``, and gamma is the same for every frame: its term (with the folded bias) is computed
  once and added. At the default 4 bands this takes the first convolution from 21 input channels to 3.
- **No concatenation in the decoder.** ``conv(cat[up(x), skip], W) = conv(up(x), W_x) + conv(skip, W_skip)``
  with the weight split along its input channels; at channels-last the concatenation was a strided copy of the
  largest tensors of the network.

Frames go through the network ``chunk`` at a time: at one thread a few frames per call keep the full-resolution
activations in cache (measured by ``bench/segmenter_scoring.py``). The module is a snapshot of the
weights it was built from; build it again after they change.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch
import torch.nn.functional as F
from torch import nn

from selfmodel.encoding import pixel_coordinate_encoding
from selfmodel.segment.net import SegmenterNet, cue_channels, logits_to_mask, normalise_input


def fold_batchnorm(
    weight: torch.Tensor,
    bias: torch.Tensor | None,
    bn_weight: torch.Tensor,
    bn_bias: torch.Tensor,
    running_mean: torch.Tensor,
    running_var: torch.Tensor,
    eps: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Weight and bias of ``conv`` followed by eval-mode ``BatchNorm2d``, as one convolution.

    Args:
        weight: (C_out, C_in, kh, kw) convolution weight; bias: (C_out,) or None.
        bn_weight, bn_bias, running_mean, running_var: (C_out,) BatchNorm parameters and statistics
            (running_var >= 0); eps > 0.

    Returns:
        (weight (C_out, C_in, kh, kw), bias (C_out,)) with ``conv(x, w, b) == bn(conv(x, weight, bias))``
        up to float rounding.

    Example:
        >>> conv, bn = nn.Conv2d(3, 4, 3, padding=1, bias=False), nn.BatchNorm2d(4).eval()
        >>> w, b = fold_batchnorm(conv.weight, None, bn.weight, bn.bias, bn.running_mean, bn.running_var, bn.eps)
        >>> x = torch.rand(2, 3, 8, 8)
        >>> bool(torch.allclose(F.conv2d(x, w, b, padding=1), bn(conv(x)), atol=1e-6))
        True
    """
    scale = bn_weight / torch.sqrt(running_var + eps)
    shift = bn_bias - running_mean * scale
    if bias is not None:
        shift = shift + bias * scale
    return weight * scale.reshape(-1, 1, 1, 1), shift


def _channels_last(t: torch.Tensor) -> torch.Tensor:
    """A channels-last copy (never a view of the trained network's weights: the module is a snapshot)."""
    return t.detach().clone(memory_format=torch.channels_last)


class _FoldedConv(nn.Module):
    """A convolution with its BatchNorm folded in, followed by the ReLU (from a ``_conv`` triple of net.py).

    ``split`` = c: the input is the concatenation [a (c channels), b] and is passed as the pair (a, b); the
    weight is kept in two halves so that nothing is concatenated.
    """

    def __init__(self, conv: nn.Conv2d, bn: nn.BatchNorm2d, split: int | None = None) -> None:
        super().__init__()
        w, b = fold_batchnorm(conv.weight, conv.bias, bn.weight, bn.bias, bn.running_mean, bn.running_var, bn.eps)
        self.split = split
        self.register_buffer("weight", _channels_last(w))
        self.register_buffer("bias", b.detach().clone())
        if split is not None:
            self.register_buffer("weight_a", _channels_last(w[:, :split]))
            self.register_buffer("weight_b", _channels_last(w[:, split:]))
        self.padding, self.dilation = conv.padding, conv.dilation

    def conv(self, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
        return F.conv2d(x, weight, bias, padding=self.padding, dilation=self.dilation)

    def forward(self, x: torch.Tensor, skip: torch.Tensor | None = None) -> torch.Tensor:
        if skip is None:
            return self.conv(x, self.weight, self.bias).relu_()
        return self.conv(x, self.weight_a, self.bias).add_(self.conv(skip, self.weight_b, None)).relu_()


def _folded_block(block: nn.Sequential, split: int | None = None) -> nn.ModuleList:
    """The (Conv2d, BatchNorm2d, ReLU) triples of a net.py block as folded convolutions (the first split)."""
    layers = list(block)
    if len(layers) % 3 or not all(
        isinstance(c, nn.Conv2d) and isinstance(n, nn.BatchNorm2d) and isinstance(r, nn.ReLU)
        for c, n, r in zip(layers[::3], layers[1::3], layers[2::3], strict=True)
    ):
        raise ValueError("InferenceSegmenterNet expects blocks of (Conv2d, BatchNorm2d, ReLU) triples")
    pairs = list(zip(layers[::3], layers[1::3], strict=True))
    return nn.ModuleList(_FoldedConv(c, n, split if k == 0 else None) for k, (c, n) in enumerate(pairs))


class InferenceSegmenterNet(nn.Module):
    """:class:`SegmenterNet`'s logits (eval mode) with BatchNorm folded, the positional-encoding term cached and
    no decoder concatenation (see the module docstring).

    Args:
        net: the trained network (its weights are copied; later changes to ``net`` are not seen).
        chunk: frames per network call (>= 1; None: the whole batch at once).

    Input: image (B, 3, H, W) in [0, 1] (and, with a motion cue, a reference of the same shape).
    Output: logits (B, 2, H, W), equal to ``net.eval()(image)`` up to float rounding.

    Example:
        >>> net = SegmenterNet(pe_bands=2, width=4).eval()
        >>> fast = InferenceSegmenterNet(net, chunk=2)
        >>> x = torch.rand(3, 3, 20, 20)
        >>> bool(torch.allclose(fast(x), net(x), atol=1e-4))
        True
    """

    def __init__(self, net: SegmenterNet, chunk: int | None = 8) -> None:
        super().__init__()
        if chunk is not None and chunk < 1:
            raise ValueError(f"chunk must be >= 1 or None, got {chunk}")
        self.chunk = chunk
        self.motion, self.pe_bands, self.pe_channels = net.motion, net.pe_bands, net.pe_channels
        self.input_norm = net.input_norm
        self.down = nn.ModuleList(_folded_block(b) for b in net.down)
        # decoder level k sees cat[upsampled level k + 1 (widths[k + 1] channels), skip of level k]
        widths = [block[-1].weight.shape[0] for block in self.down]
        depth = len(widths) - 1
        self.up = nn.ModuleList(
            _folded_block(b, split=widths[depth - i]) for i, b in enumerate(net.up)
        )
        w = self.down[0][0].weight
        # input channels of the first convolution: [image (3), gamma (pe_channels), motion cue (3 or 0)]
        pe = slice(3, 3 + self.pe_channels)
        self.register_buffer("first_frame_weight", _channels_last(torch.cat([w[:, :3], w[:, pe.stop :]], dim=1)))
        self.register_buffer("first_pe_weight", w[:, pe].detach().clone(memory_format=torch.contiguous_format))
        self.register_buffer("head_weight", _channels_last(net.head.weight))
        self.register_buffer("head_bias", net.head.bias.detach().clone())
        self._pe_terms: dict[tuple, torch.Tensor] = {}

    def first_term(self, height: int, width: int, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
        """(1, C, H, W): the positional encoding's share of the first convolution plus its folded bias."""
        key = (height, width, device, dtype)
        if key not in self._pe_terms:
            first = self.down[0][0]
            bias = first.bias.to(device=device, dtype=dtype)
            if self.pe_channels:
                pe = pixel_coordinate_encoding(height, width, self.pe_bands).to(device=device, dtype=dtype)[None]
                w = self.first_pe_weight.to(device=device, dtype=dtype)
                term = first.conv(pe, w, bias)
            else:
                term = bias.reshape(1, -1, 1, 1).expand(1, -1, height, width)
            self._pe_terms[key] = term.contiguous(memory_format=torch.channels_last)
        return self._pe_terms[key]

    def _logits(
        self, image: torch.Tensor, reference: torch.Tensor | None, prior: torch.Tensor | None = None
    ) -> torch.Tensor:
        image = normalise_input(image, self.input_norm)  # the network's own input normalisation (net.py)
        cue = cue_channels(image, reference, prior, self.motion, self.input_norm)
        x = image if cue is None else torch.cat([image, cue], dim=1)
        x = x.contiguous(memory_format=torch.channels_last)
        first = self.down[0][0]
        x = first.conv(x, self.first_frame_weight, None)
        x = x.add_(self.first_term(*x.shape[-2:], x.device, x.dtype)).relu_()
        for layer in self.down[0][1:]:
            x = layer(x)
        skips = [x]
        for block in self.down[1:]:
            x = F.max_pool2d(x, 2, ceil_mode=True)
            for layer in block:
                x = layer(x)
            skips.append(x)
        for block, skip in zip(self.up, reversed(skips[:-1]), strict=True):
            x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            x = block[0](x, skip)  # conv(cat[x, skip]) as the sum of the weight's two halves
            for layer in block[1:]:
                x = layer(x)
        return F.conv2d(x, self.head_weight, self.head_bias)

    @torch.no_grad()
    def forward(
        self, image: torch.Tensor, reference: torch.Tensor | None = None, prior: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Logits (B, 2, H, W) for image (B, 3, H, W) in [0, 1] (and its reference, with a motion cue; its
        plate and support (B, 4, H, W) and optionally a prior (B, 1, H, W), with the recording cue)."""
        if image.ndim != 4 or image.shape[1] != 3:
            raise ValueError(f"expected an image of shape (B, 3, H, W), got {tuple(image.shape)}")
        if reference is not None and self.motion in ("diff", "both") and reference.shape != image.shape:
            raise ValueError(f"reference {tuple(reference.shape)} must match image {tuple(image.shape)}")
        n = image.shape[0]
        step = n if self.chunk is None else self.chunk
        if n <= step:
            return self._logits(image, reference, prior)
        cut = lambda x, i: None if x is None else x[i : i + step]  # noqa: E731
        parts = [self._logits(image[i : i + step], cut(reference, i), cut(prior, i)) for i in range(0, n, step)]
        return torch.cat(parts)


class InferenceSegmenter(nn.Module):
    """A trained segmenter network as a scorer's segmenter: ``forward(image, reference=None) -> (B, 1, H, W)``
    mask in {0, 1}, by :class:`InferenceSegmenterNet` (same masks as ``logits_to_mask(net(image))`` up to
    float rounding of the logits).

    Args:
        net: the trained :class:`SegmenterNet`; chunk: frames per network call (see
            :class:`InferenceSegmenterNet`).

    Example:
        >>> seg = InferenceSegmenter(SegmenterNet(pe_bands=2, width=4).eval())
        >>> seg(torch.rand(2, 3, 16, 16)).shape
        torch.Size([2, 1, 16, 16])
    """

    def __init__(self, net: SegmenterNet, chunk: int | None = 8) -> None:
        super().__init__()
        self.net = InferenceSegmenterNet(net, chunk)

    @property
    def uses_reference(self) -> bool:
        return self.net.motion in ("diff", "both")  # a reference frame (the recording cue makes its own plate)

    @torch.no_grad()
    def forward(
        self, image: torch.Tensor, reference: torch.Tensor | None = None, prior: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Mask (B, 1, H, W) for image (B, 3, H, W) in [0, 1]; ``reference`` is required with a cue (the
        recording cue's plate and support; ``prior``: its optional prior silhouette)."""
        return logits_to_mask(self.net(image, reference, prior))


@contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run the block at ``n`` torch threads (None: as it is), then restore the count before it.

    Example:
        >>> before = torch.get_num_threads()
        >>> with torch_threads(1):
        ...     torch.get_num_threads()
        1
        >>> torch.get_num_threads() == before
        True
    """
    before = torch.get_num_threads()
    if n is not None and n != before:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)


class AtThreads(nn.Module):
    """A segmenter run at ``threads`` torch threads, the rest of the program at its own count.

    For scoring (``model.evaluation.num_threads``): the network's convolutions are the work a second thread can
    share; the per-frame work around it (the loader, the colour threshold) stays at the program's count. The
    config's default is every CPU (``all``): on a quiet 2-core machine two threads score a folder ~1.6x faster
    than one; on a machine whose cores are busy with other jobs a second thread made the network about 3x
    slower (the threads wait for each other), so there set ``model.evaluation.num_threads=1``. Measured not to
    change the masks (docs/segmenter.md, "Scoring speed": all test/... metrics, ``segmentation.csv`` and
    the picture grids of the 2,000-frame folder bit-identical at one and two threads).

    Args:
        segmenter: ``forward(image, reference=None) -> (B, 1, H, W)``; threads: >= 1.

    Example:
        >>> seg = AtThreads(InferenceSegmenter(SegmenterNet(pe_bands=2, width=4).eval()), threads=1)
        >>> seg(torch.rand(2, 3, 16, 16)).shape
        torch.Size([2, 1, 16, 16])
    """

    def __init__(self, segmenter: nn.Module, threads: int) -> None:
        super().__init__()
        if threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        self.segmenter, self.threads = segmenter, threads

    @property
    def uses_reference(self) -> bool:
        return bool(getattr(self.segmenter, "uses_reference", False))

    def forward(self, image: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        """The segmenter's mask (B, 1, H, W), computed at ``threads`` threads."""
        with torch_threads(self.threads):
            return self.segmenter(image, reference)


__all__ = ["AtThreads", "InferenceSegmenter", "InferenceSegmenterNet", "fold_batchnorm", "torch_threads"]
