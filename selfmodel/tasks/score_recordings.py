"""Score a folder of recordings: each recording segmented as a whole, and, when it is long enough, a self-model
fitted to it and its silhouettes used to segment it again.

    python -m selfmodel.tasks.score_recordings data.path=DIR                   # the shipped segmenter of recordings
    python -m selfmodel.tasks.score_recordings data.path=DIR noise=sp noise.p=0.1 denoise=auto
    python -m selfmodel.tasks.score_recordings data.path=DIR loop.min_frames=100000   # never the self-model loop

The folder is a labelled folder with ``recordings.csv`` (:mod:`selfmodel.data.labelled`); its masks only score.
For every recording, in the order of the file:

1. the frames (after ``noise=`` and ``denoise=``) go through the segmenter of recordings (``segment=``, default
   :func:`~selfmodel.segment.recording.recording_segmenter`) pass by pass (``pass1``, ``pass2``, ...);
2. a recording of at least ``loop.min_frames`` frames then trains a self-model (``model=ffksm``) on its frames
   and joint angles alone, for ``loop.minutes`` (its training masks are the segmenter's, segmented again with the
   self-model's silhouettes at ``model.module.recording_rounds``: :mod:`selfmodel.ffksm.recording_loop`);
3. every frame of the recording is segmented once more with the trained self-model's silhouettes as the prior
   (``final``).

It writes ``recordings.csv`` (one row per recording and stage: IoU, F1, frames), ``families.csv`` (the last
stage per family, when the folder has ``families.csv``) and ``metrics.json`` into ``out_dir``.
"""

from __future__ import annotations

import csv
import io
import json
import time
from pathlib import Path

import lightning as L
import numpy as np
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, open_dict

from selfmodel.base.atomic import atomic_write_text
from selfmodel.base.builders import instantiate_optional
from selfmodel.base.commands import positive_option, run_command
from selfmodel.data.labelled import LabelledDataModule, LabelledSet, read_labelled
from selfmodel.ffksm.build import build_ffksm
from selfmodel.metrics.mask import confusion_counts, iou_f1
from selfmodel.pipeline import MaskPipeline
from selfmodel.training.lightning_data import TrainingData


def _frames(labelled: LabelledSet, resolution: int, noise, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The folder's frames (N, 3, R, R) in [0, 1] (after ``noise``, seeded per frame) and masks (N, 1, R, R)."""
    dm = LabelledDataModule.from_set(labelled, resolution=resolution, noise=noise, seed=seed)
    batches = list(dm.loader("test", batch_size=128))
    return torch.cat([b["image"] for b in batches]), torch.cat([b["mask"] for b in batches])


def fit_self_model(cfg: DictConfig, labelled: LabelledSet, pipeline: MaskPipeline, minutes: float, out: Path):
    """A self-model trained for ``minutes`` on one recording's frames and joint angles (``cfg.model``), its
    masks made by ``pipeline`` (the loop of :mod:`selfmodel.ffksm.recording_loop`)."""
    dm = LabelledDataModule.from_set(labelled, resolution=int(cfg.data.resolution), fractions=(0.9, 0.05, 0.05),
                                     batch_size=int(cfg.data.batch_size), seed=int(cfg.seed))
    module = build_ffksm(cfg, dm)
    module.pipeline = pipeline
    seconds = int(round(minutes * 60))
    L.seed_everything(int(cfg.seed), verbose=False)
    trainer = L.Trainer(max_time={"seconds": seconds}, max_steps=-1, accelerator="cpu", logger=False,
                        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                        num_sanity_val_steps=0, limit_val_batches=0, default_root_dir=str(out))
    trainer.fit(module, datamodule=TrainingData(dm))
    return module.eval()


def score_recordings(cfg: DictConfig) -> dict[str, float]:
    """Run the stages of the module docstring over ``cfg.data.path``; returns the metrics it writes."""
    labelled = read_labelled(cfg.data.path)
    if labelled.recordings is None:
        raise ValueError(f"data.path {cfg.data.path} has no recordings.csv: score single frames with "
                         "evaluate.py model=segmenter data=labelled")
    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pipeline = MaskPipeline(instantiate_optional(cfg.get("denoise")), instantiate(cfg.segment))
    images, truth = _frames(labelled, int(cfg.data.resolution), instantiate_optional(cfg.get("noise")),
                            int(cfg.seed))
    min_frames = positive_option(cfg.loop, "min_frames", int)
    minutes = positive_option(cfg.loop, "minutes", float)
    rows, final = [], torch.zeros_like(truth)
    ids = labelled.recordings
    for r in dict.fromkeys(ids.tolist()):
        idx = torch.from_numpy(np.flatnonzero(ids == r))
        started = time.perf_counter()
        passes: list[torch.Tensor] = []
        masks = pipeline.segment_recording(images[idx], rounds=passes)
        stages = {f"pass{k + 1}": m for k, m in enumerate(passes)}
        if len(idx) >= min_frames:
            model = fit_self_model(cfg, labelled.subset(idx.numpy()), pipeline, minutes, out / f"recording_{r}")
            for k, iou in enumerate(model.round_ious):
                rows.append({"recording": r, "stage": f"training_round{k}", "iou": iou, "f1": None,
                             "frames": len(model.train_masks)})
            prior = model.silhouettes_of_poses(torch.from_numpy(labelled.q[idx.numpy()]))
            masks = pipeline.segment_recording(images[idx], prior=prior)
            stages["final"] = masks
        final[idx] = masks
        for stage, m in stages.items():
            iou, f1 = iou_f1(confusion_counts(m, truth[idx]))
            rows.append({"recording": r, "stage": stage, "iou": iou, "f1": f1, "frames": len(idx)})
        print(f"recording {r}: {len(idx)} frames, " + ", ".join(
            f"{row['stage']} IoU {row['iou']:.3f}" for row in rows if row["recording"] == r and row["iou"] is not None)
            + f" ({time.perf_counter() - started:.0f} s)")
    counts = confusion_counts(final, truth)
    iou, f1 = iou_f1(counts)
    metrics = {"test/iou": iou, "test/f1": f1, "test/n": len(truth), "test/recordings": len(set(ids.tolist()))}
    fam_rows = []
    if labelled.families is not None:
        names = np.array(labelled.families)
        for fam in dict.fromkeys(labelled.families):
            sel = torch.from_numpy(np.flatnonzero(names == fam))
            fi, ff = iou_f1(counts[sel])
            metrics[f"test/{fam}/iou"], metrics[f"test/{fam}/f1"] = fi, ff
            fam_rows.append({"family": fam, "iou": fi, "f1": ff, "frames": len(sel)})
    _write_csv(out / "recordings.csv", rows)
    if fam_rows:
        _write_csv(out / "families.csv", fam_rows)
    atomic_write_text(out / "metrics.json", json.dumps(metrics, indent=2, sort_keys=True))
    return metrics


def _write_csv(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


USAGE = "python -m selfmodel.tasks.score_recordings data.path=DIR [out_dir=DIR] [key=value ...]  (docs/recordings.md)"


def score_from_config(cfg: DictConfig, choices: dict) -> int:
    if cfg.data.get("path") in (None, "", "???"):
        raise ValueError(f"data.path is required; {USAGE}")
    if cfg.get("num_threads"):
        torch.set_num_threads(int(cfg.num_threads))
    if not cfg.get("out_dir"):
        with open_dict(cfg):
            cfg.out_dir = str(Path("outputs") / "score_recordings" / Path(str(cfg.data.path)).name)
    metrics = score_recordings(cfg)
    print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in metrics.items()}, indent=1))
    print(f"written: {cfg.out_dir}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_command("score_recordings", score_from_config, argv, usage=USAGE)


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["fit_self_model", "score_recordings"]
