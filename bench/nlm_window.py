"""NLM's search window judged by the masks it leaves, not only by PSNR: how ``denoise=auto``'s Gaussian route
was chosen.

    MUJOCO_GL=egl .venv/bin/python bench/nlm_window.py            # 200 validation images per cell (~4 min)
    MUJOCO_GL=egl .venv/bin/python bench/nlm_window.py --quick    # 50 images, fewer levels

Validation poses of the simulated arm (never the test poses the segmenter's held-out grid scores), in front of
the white wall and of the training clutter families (the generators' training seed stream: no held-out
scene), under Gaussian noise. Per level and search window: the robot-mask IoU of FFKSM's colour threshold on
the white wall, of the shipped learned segmenter in clutter (and on the wall), the PSNR of the filtered image
against the clean one, and images/s. Each window is our :class:`~selfmodel.denoise.NLM` with the router's other
settings (3×3 patches, h = 0.7σ·(25/σ)^0.3, declipped) and the true σ, so only the window differs. Row
"raw" is the noisy image as it is. images/s: the fastest of up to 3 runs per batch of 50, without autograd,
averaged over the batches of both scenes; indicative on a shared machine. Prints; asserts nothing.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from rich.console import Console
from rich.table import Table
from torch.utils.data import DataLoader, Subset

from selfmodel.background.composited import ProceduralBackground, WhiteBackground
from selfmodel.corrupt.noise import GaussianNoise
from selfmodel.data.dataset import CompositedDataset
from selfmodel.data.sim import SimDataModule
from selfmodel.denoise import NLM
from selfmodel.segment.color import ColorThresholdSegmenter
from selfmodel.segment.evaluate import score_segmenters
from selfmodel.segment.learned import LearnedSegmenter
from timing import timed  # bench/timing.py: the script's own folder is on sys.path


def _batches(renders, seed: int, background, noise, poses: range) -> list[dict]:
    ds = CompositedDataset(renders, "val", seed, background=background, noise=noise)
    return list(DataLoader(Subset(ds, poses), batch_size=50))


def _psnr(out: torch.Tensor, clean: torch.Tensor) -> float:
    mse = ((out - clean) ** 2).flatten(1).mean(1).clamp_min(1e-12)
    return float((10 * torch.log10(1.0 / mse)).mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="50 images per cell, σ 25 and 50 only")
    ap.add_argument("--windows", type=int, nargs="+", default=[5, 7, 9, 13])
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    n = 50 if args.quick else 200
    sigmas = (25.0, 50.0) if args.quick else (15.0, 25.0, 40.0, 50.0)
    poses = range(200, 200 + n)  # past val_subset's first 64 poses, which steered training
    dm = SimDataModule(
        n_train=16,
        n_val=200 + n,
        n_test=16,
        seed=0,
        cache_dir=str(Path(".cache/renders").resolve()),
        progress=False,
    )
    dm.setup("fit")
    renders = dm.renders["val"]
    learned, colour = LearnedSegmenter("default"), ColorThresholdSegmenter(0.35)
    scenes = {
        "white": (WhiteBackground(), {"colour": colour, "learned": learned}),
        "clutter": (ProceduralBackground("mixed"), {"learned": learned}),
    }
    table = Table(title=f"NLM search window, {n} validation images per cell (100×100), true σ")
    for col in (
        "σ",
        "window",
        "colour IoU, white",
        "learned IoU, white",
        "learned IoU, clutter",
        "PSNR white",
        "PSNR clutter",
        "img/s",
    ):
        table.add_column(col, justify="right")
    for sigma in sigmas:
        cells = {}
        for name, (bg, segs) in scenes.items():
            noisy = _batches(renders, dm.seed, bg, GaussianNoise(sigma), poses)
            clean = torch.cat([b["image"] for b in _batches(renders, dm.seed, bg, None, poses)])
            cells[name] = (noisy, clean, segs)
        for window in [None, *args.windows]:
            row, rate = {}, []
            for name, (noisy, clean, segs) in cells.items():
                outs = []
                for b in noisy:
                    if window is None:
                        outs.append(b["image"])
                        continue
                    out, r = timed(NLM(sigma=sigma, search_size=window), b["image"], max_runs=3)
                    outs.append(out.clamp(0, 1))
                    rate.append(r)
                filtered = [{"image": o, "mask": b["mask"]} for o, b in zip(outs, noisy, strict=True)]
                scores, _ = score_segmenters(segs, filtered)
                row[name] = ({k: v["iou"] for k, v in scores.items()}, _psnr(torch.cat(outs), clean))
            table.add_row(
                f"{sigma:g}",
                "raw" if window is None else f"{window}×{window}",
                f"{row['white'][0]['colour']:.3f}",
                f"{row['white'][0]['learned']:.3f}",
                f"{row['clutter'][0]['learned']:.3f}",
                f"{row['white'][1]:.2f}",
                f"{row['clutter'][1]:.2f}",
                f"{sum(rate) / len(rate):.0f}" if rate else "",
            )
    Console().print(table)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")


if __name__ == "__main__":
    main()
