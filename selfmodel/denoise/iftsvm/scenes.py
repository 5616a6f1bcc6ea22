"""Training and test scenes with known clean images for fitting the IFT-SVM-guided filters.

:func:`arm_scenes`: renders of the simulated arm (``sim.arm``) at random valid poses in front of a white wall or
procedural clutter; :func:`robot_scenes`: drawn robot-like scenes (a base block and three dark links), which need
no OpenGL. Both return images in [0, 1] and the robot's masks.
"""

from __future__ import annotations

import math

import torch

from selfmodel.background.composited import ProceduralBackground, composite
from sim.arm import ArmSimulator


def _segment_distance(px: torch.Tensor, py: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    d = b - a
    t = (((px - a[0]) * d[0] + (py - a[1]) * d[1]) / (d @ d).clamp_min(1e-9)).clamp(0, 1)
    return torch.hypot(px - a[0] - t * d[0], py - a[1] - t * d[1])


def robot_scenes(
    n: int, generator: torch.Generator, size: int = 100, clutter: float = 0.5
) -> tuple[torch.Tensor, torch.Tensor]:
    """Robot-like test scenes with ground truth.

    A white base block at the bottom and three dark, anti-aliased links of random angles and widths (the
    movable links) in front of a white wall or, with probability ``clutter``, a procedural clutter background.

    Returns:
        images (n, 3, size, size) in [0, 1] and robot masks (n, 1, size, size) in {0, 1}.
    """
    clutter_bg = ProceduralBackground()
    ys, xs = torch.meshgrid(
        torch.arange(size, dtype=torch.float32), torch.arange(size, dtype=torch.float32), indexing="ij"
    )
    images, masks = [], []
    for _ in range(n):
        u = torch.rand(12, generator=generator)
        use_clutter = float(u[0]) < clutter
        img = clutter_bg.sample(generator, size, size) if use_clutter else torch.ones(3, size, size)
        base_w, base_h = size * (0.18 + 0.1 * u[1]), size * (0.12 + 0.06 * u[2])
        cx = size * (0.4 + 0.2 * u[3])
        base = ((xs - cx).abs() < base_w / 2) & (ys > size - base_h)
        img = torch.where(base, torch.tensor(0.93).view(1, 1, 1) - 0.05 * (ys / size), img)
        joint = torch.stack([cx, size - base_h])
        angle = -math.pi / 2 + (float(u[4]) - 0.5) * 1.6
        robot = torch.zeros(size, size)
        for k in range(3):
            length = size * (0.22 + 0.12 * float(u[5 + k]))
            angle += (float(u[8 + k]) - 0.5) * 2.4
            end = joint + length * torch.tensor([math.cos(angle), math.sin(angle)])
            width = size * (0.035 + 0.025 * float(u[11])) * (1 - 0.2 * k)
            dist = _segment_distance(xs, ys, joint, end)
            robot = torch.maximum(robot, (width - dist + 0.5).clamp(0, 1))
            joint = end
        shade = 0.06 + 0.08 * (xs / size)
        img = img * (1 - robot) + robot * shade
        images.append(img.clamp(0, 1))
        masks.append((robot > 0.5).float()[None])
    return torch.stack(images), torch.stack(masks)


def arm_scenes(n: int, generator: torch.Generator, clutter: float = 0.5, resolution: int = 100,
               seed_offset: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Renders of the simulated arm (sim.arm) at random valid poses, composited on white or clutter.

    Returns:
        images (n, 3, R, R) in [0, 1] and robot masks (n, 1, R, R) in {0, 1}.
    """
    seed = int(torch.randint(0, 2**31, (1,), generator=generator))
    with ArmSimulator(resolution=resolution) as sim:
        r = sim.render_many(sim.sample_valid_poses(n, rng=seed))
    fg = torch.from_numpy(r.rgb).permute(0, 3, 1, 2).float() / 255.0
    geom = torch.from_numpy(r.geometry_mask)[:, None]
    bg_clutter = ProceduralBackground(seed_offset=seed_offset)
    backgrounds = []
    for _ in range(n):
        use = float(torch.rand(1, generator=generator)) < clutter
        white = torch.ones(3, resolution, resolution)
        backgrounds.append(bg_clutter.sample(generator, resolution, resolution) if use else white)
    images = composite(fg, geom, torch.stack(backgrounds))
    return images.clamp(0, 1), torch.from_numpy(r.robot_mask)[:, None].float()
