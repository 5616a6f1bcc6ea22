"""Positional encoding shared by the FFKSM self-model and the learned segmenter.

gamma(x) = [x, sin(2^0 pi x), cos(2^0 pi x), ..., sin(2^(L-1) pi x), cos(2^(L-1) pi x)]
"""

from __future__ import annotations

import math

import torch
from torch import nn


def positional_encoding(x: torch.Tensor, num_frequencies: int, include_input: bool = True) -> torch.Tensor:
    """Encode the last dimension of ``x`` with sines and cosines of ``num_frequencies`` octaves.

    Args:
        x: (..., D) tensor.
        num_frequencies: L >= 0; frequencies are 2^0 pi ... 2^(L-1) pi.
        include_input: prepend x itself (the identity term).

    Returns:
        (..., D * (include_input + 2 L)) tensor, ordered [x, sin(f0 x), cos(f0 x), sin(f1 x), ...],
        each block of D channels.
    """
    if num_frequencies < 0:
        raise ValueError(f"num_frequencies must be >= 0, got {num_frequencies}")
    parts = [x] if include_input else []
    for k in range(num_frequencies):
        freq = (2.0**k) * math.pi
        parts.append(torch.sin(freq * x))
        parts.append(torch.cos(freq * x))
    if not parts:
        return x[..., :0]
    return torch.cat(parts, dim=-1)


def positional_encoding_linear(
    x: torch.Tensor, num_frequencies: int, weight: torch.Tensor, bias: torch.Tensor
) -> torch.Tensor:
    """``F.linear(positional_encoding(x, L), weight, bias)`` without materialising the concatenation.

    The identity block and the sine/cosine blocks go through two matrix products into one output, and the
    cosines are sines shifted by pi/2, so the encoding costs one elementwise pass instead of 2 L + 1 pieces
    and a copy. Same result up to float rounding.

    Args:
        x: (..., D) tensor.
        weight: (F, D * (1 + 2 L)) in the column order of :func:`positional_encoding`.
        bias: (F,).
    Returns:
        (..., F) tensor.
    """
    d = x.shape[-1]
    flat = x.reshape(-1, d)
    out = torch.addmm(bias, flat, weight[:, :d].T)
    if num_frequencies > 0:
        freqs = (2.0 ** torch.arange(num_frequencies, dtype=x.dtype, device=x.device)) * math.pi
        phase = torch.tensor([0.0, math.pi / 2], dtype=x.dtype, device=x.device)
        z = torch.addcmul(phase[None, None, :, None], flat[:, None, None, :], freqs[None, :, None, None])
        waves = z.sin_() if not z.requires_grad else z.sin()  # (N, L, 2, D): sin, cos per octave
        out = torch.addmm(out, waves.reshape(len(flat), -1), weight[:, d:].T)
    return out.reshape(*x.shape[:-1], weight.shape[0])


def encoded_dim(in_dim: int, num_frequencies: int, include_input: bool = True) -> int:
    """Number of channels ``positional_encoding`` produces for ``in_dim`` inputs."""
    return in_dim * (int(include_input) + 2 * num_frequencies)


class PositionalEncoding(nn.Module):
    """Thin module around :func:`positional_encoding`."""

    def __init__(self, in_dim: int, num_frequencies: int, include_input: bool = True) -> None:
        super().__init__()
        self.in_dim = in_dim
        self.num_frequencies = num_frequencies
        self.include_input = include_input
        self.out_dim = encoded_dim(in_dim, num_frequencies, include_input)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return positional_encoding(x, self.num_frequencies, self.include_input)


def pixel_coordinate_encoding(height: int, width: int, num_frequencies: int) -> torch.Tensor:
    """Positional encoding of normalised pixel coordinates as an image.

    Coordinates are pixel centres mapped to [-1, 1] (x along width, y along height).

    Returns:
        (2 * (1 + 2 L), H, W) tensor; with L = 0 only the raw (x, y) channels.
    """
    ys = (torch.arange(height, dtype=torch.float32) + 0.5) / height * 2 - 1
    xs = (torch.arange(width, dtype=torch.float32) + 0.5) / width * 2 - 1
    grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")
    coords = torch.stack([grid_x, grid_y], dim=-1)  # (H, W, 2)
    return positional_encoding(coords, num_frequencies).permute(2, 0, 1).contiguous()
