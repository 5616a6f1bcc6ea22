"""Score a denoiser on the test frames: PSNR and SSIM against the clean frame, and what survives for the
self-model (IoU, F1 and boundary F1 of FFKSM's colour-threshold mask against the ground truth)."""

from __future__ import annotations

import time
from pathlib import Path

import torch
from rich.progress import track
from torch import nn

from selfmodel.denoise.figures import denoise_grid
from selfmodel.metrics.image import boundary_f1, psnr, ssim
from selfmodel.metrics.mask import mask_f1, mask_iou
from selfmodel.segment.color import color_threshold_mask


@torch.no_grad()
def evaluate_denoiser(model: nn.Module, datamodule, out_dir: Path, cfg) -> dict:
    model.eval()
    sums: dict[str, list[torch.Tensor]] = {}
    masks: dict[str, list[torch.Tensor]] = {"noisy": [], "denoised": [], "gt": []}
    kinds_true, kinds_pred = [], []
    seconds, n_images, example = 0.0, 0, None
    for batch in track(datamodule.test_dataloader(), description="denoising test frames", transient=True):
        noisy, clean, gt = batch["image"], batch["clean"], batch["mask"]
        t0 = time.perf_counter()
        out = model(noisy).clamp(0, 1)
        seconds += time.perf_counter() - t0
        n_images += len(noisy)
        detection = getattr(model, "last_detection", None)
        if detection is not None:
            kinds_pred.append(detection.kind)
            kinds_true.append(batch["noise_kind"])
        m_noisy, m_out = color_threshold_mask(noisy), color_threshold_mask(out)
        for key, value in (
            ("psnr_noisy", psnr(noisy, clean)),
            ("psnr", psnr(out, clean)),
            ("ssim_noisy", ssim(noisy, clean)),
            ("ssim", ssim(out, clean)),
            ("boundary_f1_noisy", boundary_f1(m_noisy, gt)),
            ("boundary_f1", boundary_f1(m_out, gt)),
        ):
            sums.setdefault(key, []).append(value)
        masks["noisy"].append(m_noisy)
        masks["denoised"].append(m_out)
        masks["gt"].append(gt)
        if example is None:
            example = (clean[:6], noisy[:6], out[:6], m_out[:6], gt[:6])
    # Frames a random corruption left clean have infinite PSNR; average what is finite, and count those.
    metrics = {}
    for key, values in sums.items():
        v = torch.cat(values)
        finite = torch.isfinite(v)
        metrics[f"test/{key}"] = float(v[finite].mean()) if finite.any() else float("nan")
        if not finite.all():
            metrics[f"test/{key}_n_identical"] = int((~finite).sum())
    gt_all = torch.cat(masks["gt"])
    metrics["test/iou_noisy"] = float(mask_iou(torch.cat(masks["noisy"]), gt_all))
    metrics["test/iou"] = float(mask_iou(torch.cat(masks["denoised"]), gt_all))
    metrics["test/f1_noisy"] = float(mask_f1(torch.cat(masks["noisy"]), gt_all))
    metrics["test/f1"] = float(mask_f1(torch.cat(masks["denoised"]), gt_all))
    metrics["test/images_per_s"] = n_images / max(seconds, 1e-9)
    if kinds_pred:
        metrics["test/detect_accuracy"] = float(
            (torch.cat(kinds_pred) == torch.cat(kinds_true)).float().mean()
        )
    if example is not None:
        denoise_grid(*example, Path(out_dir) / "test_denoised.png")
    return metrics
