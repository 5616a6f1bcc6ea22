"""Positional encoding shared by the FFKSM self-model and the learned segmenter.

gamma(x) = [x, sin(2^0 pi x), cos(2^0 pi x), ..., sin(2^(L-1) pi x), cos(2^(L-1) pi x)]
"""

from __future__ import annotations

import math

import torch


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
    d = x.shape[-1]
    n_in = d if include_input else 0
    if num_frequencies == 0:
        return x.clone() if include_input else x[..., :0]
    # Every channel's argument in one product with a block matrix of frequencies (identity first, then per
    # octave the sine and the cosine as a sine shifted by pi/2): a broadcast multiply over (N, L, 2, D) with
    # D = 3 innermost runs several times slower. Each column has one non-zero, so the arguments are exact.
    freqs = (2.0 ** torch.arange(num_frequencies, dtype=x.dtype, device=x.device)) * math.pi
    eye = torch.eye(d, dtype=x.dtype, device=x.device)
    blocks = torch.kron(freqs.repeat_interleave(2)[None, :], eye)
    phase = torch.tensor([0.0, math.pi / 2], dtype=x.dtype, device=x.device).repeat(num_frequencies)
    phase = phase.repeat_interleave(d)
    if include_input:
        blocks = torch.cat([eye, blocks], dim=1)
        phase = torch.cat([torch.zeros(d, dtype=x.dtype, device=x.device), phase])
    z = torch.addmm(phase, x.reshape(-1, d), blocks)
    if z.requires_grad:
        z = torch.cat([z[:, :n_in], torch.sin(z[:, n_in:])], dim=1)
    else:
        z[:, n_in:].sin_()
    return z.reshape(*x.shape[:-1], z.shape[1])


def encoded_dim(in_dim: int, num_frequencies: int, include_input: bool = True) -> int:
    """Number of channels ``positional_encoding`` produces for ``in_dim`` inputs."""
    return in_dim * (int(include_input) + 2 * num_frequencies)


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
