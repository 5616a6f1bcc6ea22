"""The silhouette error of the arm's exact body under the self-model's renderer: what the depth sampling alone costs.

FFKSM's silhouette is the sum of alpha * visibility over a ray's samples (clamped to 1). Even a perfect field
(alpha 1 inside the simulator's links, 0 outside: ``ArmSimulator.inside``) renders a pixel white when no sample
falls inside the arm on its ray, which happens wherever the ray's chord through the arm is shorter than the
samples' spacing. This prints that floor, as test mask MSE and as a ratio to the nearest-neighbour baseline, for
``sampling=uniform`` (stratified over the workspace sphere's chord) and ``sampling=occupied`` (the same count
over the cells an occupancy grid of the true body calls occupied, ``--grid`` cells across, dilated by one, as
``model.module.occupancy``'s training grid), centred (scoring) and jittered (training).

    .venv/bin/python bench/ffksm_sampling.py --poses 50 --samples 8,12,16,24,48,64
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402
from omegaconf import open_dict  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from selfmodel.base.builders import build_datamodule  # noqa: E402
from selfmodel.ffksm.evaluate import nearest_pose_indices  # noqa: E402
from selfmodel.ffksm.occupancy import OccupancyGrid, cell_centres, dilate_grid  # noqa: E402
from selfmodel.ffksm.samplers import SphereSampler  # noqa: E402
from selfmodel.metrics.mask import mask_mse  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def true_grid(sim, q: np.ndarray, radius: float, resolution: int) -> OccupancyGrid:
    """The occupancy grid of the arm's exact body at pose ``q``: cells whose centre or a corner is inside a
    link, dilated by one cell (world frame)."""
    centres = cell_centres(radius, resolution).reshape(-1, 3)
    half = radius / resolution
    offsets = torch.tensor([[sx, sy, sz] for sx in (-1, 0, 1) for sy in (-1, 0, 1) for sz in (-1, 0, 1)]) * half
    pts = (centres[:, None, :] + offsets[None]).reshape(-1, 3)
    inside = torch.from_numpy(sim.inside(q, pts.double().numpy())).reshape(len(centres), -1).any(1)
    return OccupancyGrid(dilate_grid(inside.reshape(resolution, resolution, resolution), 1), radius)


def perfect_render(sim, sampler: SphereSampler, origins, dirs, q: np.ndarray, grid: OccupancyGrid | None,
                   jitter: bool) -> torch.Tensor:
    """(H*W,) the FFKSM silhouette of the exact body at ``q`` (alpha 1 inside a link, visibility 1)."""
    occupied = None if grid is None else (lambda pts: grid(pts))
    s = sampler(origins[None], dirs[None], generator=torch.Generator().manual_seed(0), jitter=jitter,
                occupied=occupied)
    if s.empty:
        return s.scatter(None)[0]
    p, r, n, _ = s.points.shape
    inside = torch.from_numpy(sim.inside(q, s.points.reshape(-1, 3).double().numpy())).float()
    pix = (inside.reshape(p, r, n) * s.valid[..., None]).sum(-1).clamp(0, 1)
    return s.scatter(pix)[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--poses", type=int, default=50, help="test poses rendered")
    parser.add_argument("--samples", default="8,12,16,24,48,64", help="samples per ray, a comma list")
    parser.add_argument("--grid", type=int, default=24, help="occupancy grid cells across the workspace")
    parser.add_argument("--march", type=int, default=64, help="bins each ray is marched in for the grid")
    args, overrides = parser.parse_known_args()
    torch.set_num_threads(1)
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    with open_dict(cfg):
        cfg.paths = {"output_dir": str(ROOT / "outputs" / "bench_sampling"), "cache_dir": str(ROOT / ".cache")}
    dm = build_datamodule(cfg)
    dm.setup()
    sim = dm.simulator
    train_q, train_masks, _ = dm.split_truth("train")
    q, gt, _ = dm.split_truth("test")
    q, gt = q[: args.poses], gt[: args.poses]
    nn = float(mask_mse(train_masks[nearest_pose_indices(train_q, q)], gt).mean())
    origins, dirs = dm.camera.rays()
    radius = float(dm.workspace_radius)
    grids = [true_grid(sim, qk.double().numpy(), radius, args.grid) for qk in q]
    table = Table(title=f"the exact body's silhouette error, {len(q)} test poses (NN MSE {nn:.5f})")
    for col in ("samples per ray", "sampling", "MSE centred", "/ NN", "MSE jittered", "/ NN "):
        table.add_column(col, justify="right")
    for n in (int(v) for v in args.samples.split(",")):
        sampler = SphereSampler(n, radius, dm.camera.near, dm.camera.far, march_steps=args.march)
        for name in ("uniform", "occupied"):
            row = []
            for jitter in (False, True):
                pred = torch.stack([perfect_render(sim, sampler, origins, dirs, qk.double().numpy(),
                                                   grids[k] if name == "occupied" else None, jitter)
                                    for k, qk in enumerate(q)]).reshape(gt.shape)
                mse = float(mask_mse(pred, gt).mean())
                row += [f"{mse:.5f}", f"{mse / nn:.3f}"]
            table.add_row(str(n), name, *row)
    Console(width=140).print(table)


if __name__ == "__main__":
    main()
