"""Train the learned segmenter on a time budget and score it on held-out conditions (ablation runs).

    MUJOCO_GL=egl python bench/segmenter.py --minutes 10 --pe-bands 4 --motion none --out /tmp/seg/run

Trains like ``python train.py model=segmenter`` (simulated arm, mixed clutter, random corruptions), then
prints
a table of IoU / F1 of the learned segmenter and the colour threshold on backgrounds never used in training
(scikit-image photographs, unseen clutter scenes, optionally a held-out family) under the reference
corruptions. Prints timings; never asserts them.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import lightning as L
import torch
from torch.utils.data import DataLoader, Subset

from selfmodel.background.clutter import FAMILIES
from selfmodel.background.composited import ProceduralBackground, SamplePhotoBackground, WhiteBackground
from selfmodel.corrupt.noise import GaussianBlur, GaussianNoise, NoCorruption, RandomCorruption, SaltAndPepper
from selfmodel.data.dataset import CompositedDataset
from selfmodel.data.sim import SimDataModule
from selfmodel.segment.color import ColorThresholdSegmenter
from selfmodel.segment.evaluate import score_segmenters, table_rows, write_table
from selfmodel.segment.module import SegmenterModule
from selfmodel.training.lightning_data import TrainingData

REFERENCE = {"clean": None, "blur": GaussianBlur(1.5), "sp": SaltAndPepper(0.1), "gauss": GaussianNoise(25.0)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--max-steps", type=int, default=100000)
    ap.add_argument("--pe-bands", type=int, default=4)
    ap.add_argument("--motion", default="none")
    ap.add_argument("--width", type=int, default=12)
    ap.add_argument("--depth", type=int, default=3)
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--dice-weight", type=float, default=1.0)
    ap.add_argument("--no-corruption", action="store_true", help="train on clean images only")
    ap.add_argument("--holdout-family", default=None, help="leave this clutter family out of training")
    ap.add_argument("--n-train", type=int, default=4000)
    ap.add_argument("--n-eval", type=int, default=100)
    ap.add_argument(
        "--denoise", default=None, help="import path module:Class of a denoiser for corrupted tests"
    )
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default="/tmp/seg/run")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    families = [f for f in FAMILIES if f != args.holdout_family]
    noise = NoCorruption() if args.no_corruption else RandomCorruption(kinds=("none", "blur", "sp", "gauss"))
    dm = SimDataModule(
        n_train=args.n_train,
        n_val=64,
        n_test=max(args.n_eval, 64),
        seed=0,
        cache_dir=str(Path(".cache/renders").resolve()),
        background=ProceduralBackground(families),
        noise=noise,
        batch_size=args.batch_size,
        eval_batch_size=50,
        val_subset=64,
        motion_cue=args.motion != "none",
        progress=False,
    )
    dm.setup()
    steps = args.max_steps
    module = SegmenterModule(
        pe_bands=args.pe_bands,
        motion_cue=args.motion != "none",
        motion_input=args.motion if args.motion != "none" else "diff",
        width=args.width,
        depth=args.depth,
        lr=args.lr,
        decay_steps=None,
        dice_weight=args.dice_weight,
    )
    trainer = L.Trainer(
        accelerator="cpu",
        max_steps=steps,
        max_time={"minutes": args.minutes},
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        val_check_interval=None,
        check_val_every_n_epoch=10**6,
        num_sanity_val_steps=0,
        enable_model_summary=False,
    )
    t0 = time.time()
    trainer.fit(module, datamodule=TrainingData(dm))
    fit_s = time.time() - t0
    trainer.save_checkpoint(out / "segmenter.ckpt")
    print(
        f"fit {fit_s:.0f}s, {trainer.global_step} steps, "
        f"{trainer.global_step * args.batch_size / fit_s:.1f} img/s"
    )

    denoiser = None
    if args.denoise:
        import importlib

        mod, cls = args.denoise.split(":")
        denoiser = getattr(importlib.import_module(mod), cls)()
    backgrounds = {
        "white": WhiteBackground(),
        "photos": SamplePhotoBackground(),
        "clutter_unseen": ProceduralBackground(families, seed_offset=1),
    }
    if args.holdout_family:
        backgrounds[f"heldout_{args.holdout_family}"] = ProceduralBackground(
            args.holdout_family, seed_offset=1
        )
    segmenters = {"learned": module.eval(), "color": ColorThresholdSegmenter()}
    results = {}
    for bn, bg in backgrounds.items():
        for cn, corr in REFERENCE.items():
            if bn == "white" and cn != "clean":
                continue
            ds = CompositedDataset(
                dm.renders["test"], "test", 0, background=bg, noise=corr, motion_cue=args.motion != "none"
            )
            loader = DataLoader(Subset(ds, range(args.n_eval)), batch_size=50)
            results[(bn, cn)], _ = score_segmenters(
                segmenters, loader, denoiser if corr is not None else None
            )
    rows = table_rows(results)
    write_table(rows, out)
    print((out / "segmentation.md").read_text())
    (out / "summary.json").write_text(
        json.dumps({"args": vars(args), "fit_s": fit_s, "steps": trainer.global_step, "rows": rows}, indent=1)
    )


if __name__ == "__main__":
    main()
