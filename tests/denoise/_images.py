"""Small synthetic robot-like images with known answers: dark bars on white and on smooth textured clutter."""

from __future__ import annotations

import torch

from selfmodel.corrupt.noise import gaussian_blur


def robot_like(n: int, clutter: bool, seed: int = 0, size: int = 64) -> tuple[torch.Tensor, torch.Tensor]:
    """(n, 3, size, size) images in [0, 1] and their (n, 1, size, size) masks of the dark 'links'."""
    g = torch.Generator().manual_seed(seed)
    imgs, masks = [], []
    for _ in range(n):
        if clutter:
            t = gaussian_blur(torch.rand(1, 3, size, size, generator=g), 2.0)[0]
            img = 0.35 + 0.65 * (t - t.amin()) / (t.amax() - t.amin())
        else:
            img = torch.ones(3, size, size)
        m = torch.zeros(1, size, size)
        for _ in range(3):
            y0, x0 = torch.randint(6, size - 20, (2,), generator=g).tolist()
            h, w = torch.randint(4, 16, (2,), generator=g).tolist()
            m[:, y0 : y0 + h, x0 : x0 + w] = 1.0
        img = torch.where(m.bool().expand(3, -1, -1), torch.full_like(img, 0.05), img)
        imgs.append(img)
        masks.append(m)
    return torch.stack(imgs), torch.stack(masks)
