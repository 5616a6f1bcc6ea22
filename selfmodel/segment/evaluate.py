"""Scoring segmenters: IoU and F1 of robot masks against the simulator's ground truth, per condition.

:func:`score_segmenters` runs several segmenters over one dataloader (after an optional denoiser).
:func:`evaluate_segmenter` is what ``train.py`` / ``evaluate.py model=segmenter`` call: it scores the learned
segmenter and FFKSM's colour threshold on the configured test data and on a grid of held-out
(background x corruption) conditions, and writes a Table-I-like table (CSV + markdown) and picture grids.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from torch import nn
from torch.utils.data import DataLoader, Subset
from torchmetrics.classification import BinaryF1Score, BinaryJaccardIndex

from selfmodel.atomic import atomic_write_text
from selfmodel.data.dataset import CompositedDataset
from selfmodel.guards import guard_stage
from selfmodel.segment.color import ColorThresholdSegmenter
from selfmodel.segment.visualize import save_segmentation_grid


def _uses_reference(segmenter: nn.Module) -> bool:
    return bool(getattr(segmenter, "uses_reference", False))


@torch.no_grad()
def score_segmenters(
    segmenters: Mapping[str, nn.Module],
    dataloader,
    denoiser: nn.Module | None = None,
    max_batches: int | None = None,
    keep: int = 8,
) -> tuple[dict[str, dict[str, float]], dict]:
    """IoU and F1 (robot class, over all pixels of the loader) of every segmenter.

    Args:
        segmenters: name -> module ``forward(image, reference=None) -> (B, 1, H, W)`` in {0, 1}.
        dataloader: yields the sample dict (``image``, ``mask``; ``reference`` for motion-cue segmenters).
        denoiser: applied to ``image`` (and ``reference``) first; None: the images as they come.
        max_batches: stop after this many batches.
        keep: how many samples of the first batch to keep for pictures.

    Returns:
        ({name: {"iou", "f1", "n"}}, pictures) with pictures = {"image", "target", "masks": {name: mask}}.
    """
    if not segmenters:
        raise ValueError("score_segmenters needs at least one segmenter")
    guard_stage(denoiser, "denoiser")  # issue 14: a NaN out of a stage raises, naming the stage
    for s in segmenters.values():
        guard_stage(s, "segmenter")
    # validate_args=False: the argument check runs torch.unique over every pixel of every batch (a tenth of
    # scoring a folder of 2,000 frames); the masks are {0, 1} by the segmenters' contract.
    metrics = {n: (BinaryJaccardIndex(validate_args=False), BinaryF1Score(validate_args=False)) for n in segmenters}
    for s in segmenters.values():
        s.eval()
    pictures: dict[str, Any] = {}
    count = 0
    for b, batch in enumerate(dataloader):
        if max_batches is not None and b >= max_batches:
            break
        image, target = batch["image"], batch["mask"]
        reference = batch.get("reference")
        if denoiser is not None:
            image = denoiser(image).clamp(0, 1)
            reference = denoiser(reference).clamp(0, 1) if reference is not None else None
        count += image.shape[0]
        masks = {}
        for name, seg in segmenters.items():
            if _uses_reference(seg) and reference is None:
                raise ValueError(
                    f"segmenter {name!r} uses the motion cue: the data needs data.motion_cue=true"
                )
            pred = seg(image, reference if _uses_reference(seg) else None)
            iou, f1 = metrics[name]
            iou.update(pred.flatten(), target.flatten().long())
            f1.update(pred.flatten(), target.flatten().long())
            masks[name] = pred[:keep]
        if not pictures:
            pictures = {"image": image[:keep], "target": target[:keep], "masks": masks}
    if count == 0:
        raise ValueError("score_segmenters got an empty dataloader")
    scores = {
        n: {"iou": float(m[0].compute()), "f1": float(m[1].compute()), "n": count} for n, m in metrics.items()
    }
    return scores, pictures


def table_rows(results: Mapping[tuple[str, str], Mapping[str, Mapping[str, float]]]) -> list[dict[str, Any]]:
    """Flatten {(background, corruption): {segmenter: {"iou", "f1", "n"}}} into table rows."""
    rows = []
    for (bg, corr), scores in results.items():
        row: dict[str, Any] = {"background": bg, "corruption": corr}
        for name, s in scores.items():
            row[f"{name}_iou"], row[f"{name}_f1"] = round(s["iou"], 4), round(s["f1"], 4)
        row["n"] = next(iter(scores.values()))["n"]
        rows.append(row)
    return rows


def write_table(rows: list[dict[str, Any]], out_dir: str | os.PathLike, stem: str = "segmentation") -> None:
    """Write ``rows`` as ``{stem}.csv`` and a markdown ``{stem}.md`` (Table I of the paper, per condition)."""
    if not rows:
        raise ValueError("write_table got no rows")
    out = Path(out_dir)
    fields = list(rows[0])
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(out / f"{stem}.csv", buf.getvalue())
    md = ["| " + " | ".join(fields) + " |", "|" + "---|" * len(fields)]
    md += ["| " + " | ".join(str(r.get(f, "")) for f in fields) + " |" for r in rows]
    atomic_write_text(out / f"{stem}.md", "\n".join(md) + "\n")


def _name(obj: Any, default: str) -> str:
    if obj is None:
        return default
    return str(getattr(obj, "name", None) or type(obj).__name__)


def _instantiate(node):
    return instantiate(node) if node is not None else None


def evaluate_segmenter(
    model: nn.Module, datamodule, out_dir: str | os.PathLike, cfg=None
) -> dict[str, float]:
    """Score ``model`` and the colour threshold; write tables and pictures into ``out_dir``.

    The configured test split (``datamodule.test_dataloader()``, after ``cfg.denoise``) gives ``test/iou``,
    ``test/f1``, ``test/color_iou``, ``test/color_f1``. With ``cfg.model.evaluation.heldout_grid`` true (default
    false: scoring one folder should not re-run the whole grid), every ``cfg.model.evaluation.grid``
    background x corruption is also scored on the first ``n_poses`` test poses (after
    ``cfg.model.evaluation.denoise``, default the run's denoiser), under keys ``test/{bg}/{corruption}/...``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ev = (cfg.model.get("evaluation") if cfg is not None else None) or {}
    denoiser = _instantiate(cfg.get("denoise")) if cfg is not None else None
    threshold = 0.35
    if cfg is not None and cfg.get("segment") is not None and "threshold" in cfg.segment:
        threshold = float(cfg.segment.threshold)
    segmenters = {"learned": model, "color": ColorThresholdSegmenter(threshold)}
    max_batches = ev.get("max_batches")

    results: dict[tuple[str, str], dict] = {}
    key = (
        getattr(datamodule, "set_name", None) or _name(getattr(datamodule, "background", None), "white"),
        _name(getattr(datamodule, "noise", None), "none"),
    )
    scores, pictures = score_segmenters(segmenters, datamodule.test_dataloader(), denoiser, max_batches)
    results[key] = scores
    save_segmentation_grid(
        out / "segmentation_test.png", pictures["image"], pictures["masks"], pictures["target"]
    )
    metrics = {
        "test/iou": scores["learned"]["iou"],
        "test/f1": scores["learned"]["f1"],
        "test/color_iou": scores["color"]["iou"],
        "test/color_f1": scores["color"]["f1"],
    }

    # A labelled folder's families (data=labelled with families.csv), each scored on its own.
    family_loaders = getattr(datamodule, "family_loaders", None)
    for fam, loader in (family_loaders() if family_loaders is not None else {}).items():
        s, pics = score_segmenters(segmenters, loader, denoiser)
        results[(f"family:{fam}", key[1])] = s
        for seg_name, prefix in (("learned", ""), ("color", "color_")):
            metrics[f"test/{fam}/{prefix}iou"] = s[seg_name]["iou"]
            metrics[f"test/{fam}/{prefix}f1"] = s[seg_name]["f1"]
        save_segmentation_grid(out / f"segmentation_{fam}.png", pics["image"], pics["masks"], pics["target"])

    heldout = ev.get("heldout_grid", False)
    if not isinstance(heldout, bool):
        raise ValueError(f"model.evaluation.heldout_grid must be true or false, got {heldout!r}")
    grid = ev.get("grid") if heldout and getattr(datamodule, "supports_grid", True) else None
    if grid:
        grid_denoiser = _instantiate(ev.get("denoise")) if ev.get("denoise") is not None else denoiser
        n_poses = int(ev.get("n_poses", 100))
        renders = datamodule.renders["test"]
        for bg_name, bg_node in grid["backgrounds"].items():
            background = _instantiate(bg_node)
            for corr_name, corr_node in grid["corruptions"].items():
                noise = _instantiate(corr_node)
                ds = CompositedDataset(
                    renders,
                    "test",
                    datamodule.seed,
                    background=background,
                    noise=noise,
                    motion_cue=_uses_reference(model),
                )
                loader = DataLoader(
                    Subset(ds, range(min(n_poses, len(ds)))), batch_size=datamodule.eval_batch_size
                )
                dn = grid_denoiser if noise is not None else None
                s, pics = score_segmenters(segmenters, loader, dn)
                results[(bg_name, corr_name)] = s
                for seg_name, prefix in (("learned", ""), ("color", "color_")):
                    metrics[f"test/{bg_name}/{corr_name}/{prefix}iou"] = s[seg_name]["iou"]
                    metrics[f"test/{bg_name}/{corr_name}/{prefix}f1"] = s[seg_name]["f1"]
                save_segmentation_grid(
                    out / f"segmentation_{bg_name}_{corr_name}.png",
                    pics["image"],
                    pics["masks"],
                    pics["target"],
                )
    write_table(table_rows(results), out)
    return metrics
