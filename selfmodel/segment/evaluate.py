"""Scoring segmenters: IoU and F1 of robot masks against the simulator's ground truth, per condition.

:func:`score_segmenters` runs several segmenters over one dataloader (after an optional denoiser);
:func:`score_segmenter_groups` also scores groups of its frames (a labelled folder's families) in the same pass,
from per-frame confusion counts (:mod:`selfmodel.metrics.mask`; a set with no arm anywhere and none found
scores 1). The learned segmenter is scored in its inference form (:func:`scoring_segmenter`,
:mod:`selfmodel.segment.inference`).
:func:`evaluate_segmenter` is what ``train.py`` / ``evaluate.py model=segmenter`` call: it scores the learned
segmenter and FFKSM's colour threshold on the configured test data and on a grid of held-out
(background x corruption) conditions, and writes a Table-I-like table (CSV + markdown) and picture grids.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from hydra.utils import instantiate
from torch import nn
from torch.utils.data import DataLoader, Subset

from selfmodel.base.atomic import atomic_write_text
from selfmodel.base.finite import guard_stage
from selfmodel.data.dataset import CompositedDataset
from selfmodel.metrics.mask import confusion_counts, iou_f1
from selfmodel.segment.color import ColorThresholdSegmenter
from selfmodel.segment.inference import AtThreads, InferenceSegmenter
from selfmodel.segment.learned import DEFAULT_CHECKPOINT, TrainedSegmenter, load_segmenter_net
from selfmodel.segment.net import SegmenterNet
from selfmodel.segment.recording import DEFAULT_FRAME_SHARE, RecordingSegmenter, plate_threshold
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
    scores, pictures, _ = score_segmenter_groups(segmenters, dataloader, {}, denoiser, max_batches, keep)
    return scores, pictures


@torch.no_grad()
def score_segmenter_groups(
    segmenters: Mapping[str, nn.Module],
    dataloader,
    groups: Mapping[str, Sequence[int]],
    denoiser: nn.Module | None = None,
    max_batches: int | None = None,
    keep: int = 8,
) -> tuple[dict[str, dict[str, float]], dict, dict[str, tuple[dict[str, dict[str, float]], dict]]]:
    """Like :func:`score_segmenters`, and in the same pass every group of frames on its own (the families of a
    labelled folder): each frame goes through the denoiser and the segmenters once.

    Args:
        groups: name -> frame indices (the batches' ``index`` values; their positions in the loader when the
            batches carry no ``index``). A group none of whose frames was scanned (``max_batches``) is left out.
        keep: frames kept for pictures: the loader's first ``keep``, and each group's first ``keep`` indices.

    Returns:
        (scores, pictures) of the whole loader, and {group: (scores, pictures)}, each as
        :func:`score_segmenters` returns them.
    """
    if not segmenters:
        raise ValueError("score_segmenters needs at least one segmenter")
    guard_stage(denoiser, "denoiser")  # a NaN out of a stage raises, naming the stage
    for s in segmenters.values():
        guard_stage(s, "segmenter")
        s.eval()
    wanted = {int(i) for idx in groups.values() for i in list(idx)[:keep]}
    kept: dict[int, dict[str, Any]] = {}  # frame index -> its picture parts (image, target, masks)
    counts: dict[str, list[torch.Tensor]] = {n: [] for n in segmenters}
    indices: list[torch.Tensor] = []
    pictures: dict[str, Any] = {}
    count = 0
    for b, batch in enumerate(dataloader):
        if max_batches is not None and b >= max_batches:
            break
        image, target = batch["image"], batch["mask"]
        n = image.shape[0]
        index = batch.get("index")
        index = torch.arange(count, count + n) if index is None else torch.as_tensor(index).long()
        reference = batch.get("reference")
        if denoiser is not None:
            image = denoiser(image).clamp(0, 1)
            reference = denoiser(reference).clamp(0, 1) if reference is not None else None
        count += n
        masks = {}
        for name, seg in segmenters.items():
            if isinstance(seg, PrecomputedMasks):
                masks[name] = seg.lookup(index)
                counts[name].append(confusion_counts(masks[name], target))
                continue
            if _uses_reference(seg) and reference is None:
                raise ValueError(
                    f"segmenter {name!r} uses the motion cue: the data needs data.motion_cue=true"
                )
            masks[name] = seg(image, reference if _uses_reference(seg) else None)
            counts[name].append(confusion_counts(masks[name], target))
        indices.append(index)
        if not pictures:
            pictures = {
                "image": image[:keep], "target": target[:keep], "masks": {k: m[:keep] for k, m in masks.items()}
            }
        for pos in (k for k, i in enumerate(index.tolist()) if i in wanted):
            kept[int(index[pos])] = {"image": image[pos], "target": target[pos],
                                     "masks": {k: m[pos] for k, m in masks.items()}}
    if count == 0:
        raise ValueError("score_segmenters got an empty dataloader")
    per_frame = {n: torch.cat(c) for n, c in counts.items()}
    scanned = torch.cat(indices)
    whole = _scores(per_frame, slice(None), count)
    by_group = {}
    for group, idx in groups.items():
        members = torch.isin(scanned, torch.as_tensor(list(idx), dtype=torch.long))
        if not bool(members.any()):
            continue
        first = [kept[int(i)] for i in list(idx)[:keep] if int(i) in kept]
        pics = {
            "image": torch.stack([f["image"] for f in first]),
            "target": torch.stack([f["target"] for f in first]),
            "masks": {n: torch.stack([f["masks"][n] for f in first]) for n in segmenters},
        }
        by_group[group] = (_scores(per_frame, members, int(members.sum())), pics)
    return whole, pictures, by_group


class PrecomputedMasks(nn.Module):
    """A segmenter whose masks were made before the scoring pass (a recording's, which need the whole
    recording): :meth:`lookup` gives the masks of frame indices (the loader's ``index``)."""

    def __init__(self, masks: torch.Tensor) -> None:
        super().__init__()
        self.masks = masks

    def lookup(self, index: torch.Tensor) -> torch.Tensor:
        return self.masks[index.long()]


@torch.no_grad()
def recording_masks(
    segmenter: RecordingSegmenter, loader, recording: np.ndarray | None, denoiser: nn.Module | None = None,
    rounds: dict[int | str, torch.Tensor] | None = None,
) -> torch.Tensor:
    """Masks (N, 1, H, W) of every frame of ``loader`` (its batches' ``index`` 0..N-1), each recording
    (``recording``: (N,) ids, frames in time order) segmented as a whole by ``segmenter``, after ``denoiser``;
    frames without a recording (``recording`` None) alone. ``rounds``: filled with every pass's masks (keys 0,
    1, ...), the adapted network's (``adapted``, with ``segmenter.adapt_steps``) and the plain plate's threshold
    baseline (``plate_threshold``)."""
    images = torch.cat([batch["image"] for batch in loader])
    if denoiser is not None:
        images = torch.cat([denoiser(images[i : i + 64]).clamp(0, 1) for i in range(0, len(images), 64)])
    if recording is None:
        return torch.cat([segmenter(images[i : i + 64]) for i in range(0, len(images), 64)])
    ids = torch.as_tensor(np.asarray(recording)).long()
    out = torch.zeros(len(images), 1, *images.shape[2:])
    keys: list[int | str] = [*range(segmenter.passes), *(["adapted"] if segmenter.adapt_steps else [])]
    extra = {k: torch.zeros_like(out) for k in [*keys, "plate_threshold"]}
    for r in torch.unique(ids).tolist():
        idx = torch.nonzero(ids == r).flatten()
        kept: list[torch.Tensor] = []
        out[idx] = segmenter.segment_recording(images[idx], rounds=kept)
        for k, m in zip(keys, kept, strict=True):
            extra[k][idx] = m
        extra["plate_threshold"][idx] = plate_threshold(images[idx], window=segmenter.window,
                                                        stride=segmenter.stride)
    if rounds is not None:
        rounds.update(extra)
    return out


def _scores(per_frame: Mapping[str, torch.Tensor], rows, n: int) -> dict[str, dict[str, float]]:
    out = {}
    for name, c in per_frame.items():
        iou, f1 = iou_f1(c[rows])
        out[name] = {"iou": iou, "f1": f1, "n": n}
    return out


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


def scoring_segmenter(model: nn.Module, evaluation: Mapping[str, Any] | None = None) -> nn.Module:
    """The segmenter that scores ``model``: its network in inference form (:class:`InferenceSegmenter`: BatchNorm
    folded, ``evaluation.net_batch`` frames per call) when ``evaluation.fold_batchnorm`` (default true) and
    ``model`` holds a :class:`SegmenterNet` as ``net``; else ``model`` itself. Either runs at
    ``evaluation.num_threads`` torch threads (:class:`AtThreads`; the loader, the colour threshold and the
    counts stay at the run's own count: small per-frame operations only lose from a second thread)."""
    ev = evaluation or {}
    threads = scoring_threads_setting(ev)
    fold = ev.get("fold_batchnorm", True)
    if not isinstance(fold, bool):
        raise ValueError(f"model.evaluation.fold_batchnorm must be true or false, got {fold!r}")
    chunk = ev.get("net_batch", 16)
    if chunk is not None and (isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1):
        raise ValueError(f"model.evaluation.net_batch must be an integer >= 1 or null, got {chunk!r}")
    net = getattr(model, "net", None)
    scorer = InferenceSegmenter(net.eval(), chunk) if fold and isinstance(net, SegmenterNet) else model
    return scorer if threads is None else AtThreads(scorer, threads)


def recording_settings(evaluation: Mapping[str, Any] | None) -> dict[str, float]:
    """The recording segmenter's settings from ``model.evaluation.recording`` (passes, window, stride,
    exclusion_px, adapt_steps, adapt_low, adapt_high, adapt_lr, frame_share; absent keys:
    :class:`RecordingSegmenter`'s defaults)."""
    node = dict((evaluation or {}).get("recording") or {})
    allowed = ("passes", "window", "stride", "exclusion_px", "adapt_steps", "adapt_low", "adapt_high", "adapt_lr",
               "frame_share")
    unknown = sorted(set(node) - set(allowed))
    if unknown:
        raise ValueError(f"model.evaluation.recording.{unknown[0]} is not a setting; allowed: {', '.join(allowed)}")
    return node


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity where the platform has one)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def scoring_threads_setting(evaluation: Mapping[str, Any] | None) -> int | None:
    """``model.evaluation.num_threads``: torch's thread count while the segmenters score: an integer >= 1,
    ``all`` (every CPU this process may use, :func:`usable_cpus`), or None (absent or null) for the run's own
    ``num_threads``."""
    n = (evaluation or {}).get("num_threads")
    if n == "all":
        return usable_cpus()
    if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
        raise ValueError(f"model.evaluation.num_threads must be an integer >= 1, all or null, got {n!r}")
    return n


def evaluate_segmenter(
    model: nn.Module, datamodule, out_dir: str | os.PathLike, cfg=None
) -> dict[str, float]:
    """Score ``model`` and the colour threshold; write tables and pictures into ``out_dir``.

    The configured test split (``datamodule.test_dataloader()``, after ``cfg.denoise``) gives ``test/iou``,
    ``test/f1``, ``test/color_iou``, ``test/color_f1``; a datamodule with ``families`` (one name per test frame,
    a labelled folder's ``families.csv``) also gives ``test/{family}/...``, from the same pass. ``model`` is
    scored through :func:`scoring_segmenter`. With ``cfg.model.evaluation.heldout_grid`` true (default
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
    max_batches = ev.get("max_batches")
    net = getattr(model, "net", None)
    per_pass: dict[int | str, torch.Tensor] = {}
    single = None
    if isinstance(net, SegmenterNet) and net.motion == "plate":
        # The recording cue: every recording of the test split segmented as a whole, then scored frame by frame.
        # At least two passes are run, so the second pass's ablation row is there whatever the configured count.
        settings = {"frame_share": DEFAULT_FRAME_SHARE, **recording_settings(ev)}  # as segment=recording's
        passes = int(settings.get("passes", RecordingSegmenter.default_passes))
        frame_net = load_segmenter_net(DEFAULT_CHECKPOINT)  # blended in with frame_share, and scored beside
        recorder = RecordingSegmenter(net, **{**settings, "passes": max(passes, 2)}, frame_net=frame_net)
        masks = recording_masks(recorder, datamodule.test_dataloader(), datamodule.recordings("test"), denoiser,
                                per_pass)
        last = "adapted" if recorder.adapt_steps else passes - 1
        learned: nn.Module = PrecomputedMasks(per_pass[last] if per_pass else masks)
        # beside it: the shipped single-frame segmenter on the same frames
        single = scoring_segmenter(TrainedSegmenter(frame_net), ev)
    else:
        learned = scoring_segmenter(model, ev)
    segmenters = {"learned": learned, "color": ColorThresholdSegmenter(threshold)}
    if single is not None:
        segmenters["single_frame"] = single
    for k, m in per_pass.items():
        segmenters[f"pass{k + 1}" if isinstance(k, int) else k] = PrecomputedMasks(m)

    results: dict[tuple[str, str], dict] = {}
    key = (
        getattr(datamodule, "set_name", None) or _name(getattr(datamodule, "background", None), "white"),
        _name(getattr(datamodule, "noise", None), "none"),
    )
    # A labelled folder's families (data=labelled with families.csv): each scored on its own, in the same pass.
    families = getattr(datamodule, "families", None) or []
    groups = {fam: [k for k, f in enumerate(families) if f == fam] for fam in dict.fromkeys(families)}
    scores, pictures, by_family = score_segmenter_groups(
        segmenters, datamodule.test_dataloader(), groups, denoiser, max_batches
    )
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
    for name in segmenters:
        if name not in ("learned", "color"):
            metrics[f"test/{name}_iou"] = scores[name]["iou"]
            metrics[f"test/{name}_f1"] = scores[name]["f1"]
    for fam, (s, pics) in by_family.items():
        results[(f"family:{fam}", key[1])] = s
        for seg_name in segmenters:
            prefix = "" if seg_name == "learned" else f"{seg_name}_"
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
