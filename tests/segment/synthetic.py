from __future__ import annotations

import torch


def synthetic_arm(n: int, size: int = 32, seed: int = 0, background: torch.Tensor | None = None):
    """Black thick polylines (the 'arm') above a white block (the 'base') on white or a given background.

    Returns image (n, 3, S, S), robot mask (n, 1, S, S) and geometry mask (robot + base).
    """
    g = torch.Generator().manual_seed(seed)
    ys, xs = torch.meshgrid(torch.arange(size) + 0.5, torch.arange(size) + 0.5, indexing="ij")
    robot = torch.zeros(n, 1, size, size, dtype=torch.bool)
    base = torch.zeros(size, size, dtype=torch.bool)
    base[int(size * 0.75) :, int(size * 0.45) : int(size * 0.55) + 1] = True
    for i in range(n):
        p = torch.tensor([size * 0.75, size * 0.5])
        for _ in range(2):
            ang = float(torch.rand(1, generator=g)) * 3.0 + 0.07
            q = p + torch.tensor([-torch.sin(torch.tensor(ang)), torch.cos(torch.tensor(ang))]) * size * 0.2
            d = q - p
            t = (((ys - p[0]) * d[0] + (xs - p[1]) * d[1]) / (d @ d)).clamp(0, 1)
            dist2 = (ys - p[0] - t * d[0]) ** 2 + (xs - p[1] - t * d[1]) ** 2
            robot[i, 0] |= dist2 <= 1.6**2
            p = q
    robot &= ~base
    geom = robot | base
    bg = torch.ones(n, 3, size, size) if background is None else background
    image = torch.where(robot, torch.full_like(bg, 0.05), torch.where(geom, torch.ones_like(bg), bg))
    return image, robot.float(), geom
