"""Hand-written sweep folders laid out as `python train.py -m ...` writes them, with known numbers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from selfmodel.ffksm.per_pose import write_per_pose

NOISE = {
    "none": {"_target_": "selfmodel.corrupt.noise.NoCorruption"},
    "blur": {"_target_": "selfmodel.corrupt.noise.GaussianBlur", "sigma": 1.5, "kernel_size": None},
    "sp": {"_target_": "selfmodel.corrupt.noise.SaltAndPepper", "p": 0.1},
    "gauss": {"_target_": "selfmodel.corrupt.noise.GaussianNoise", "sigma": 25.0},
    "random": {"_target_": "selfmodel.corrupt.noise.RandomCorruption", "kinds": ["none", "blur", "sp", "gauss"]},
}
BACKGROUND = {
    "white": {"_target_": "selfmodel.background.composited.WhiteBackground", "value": 1.0},
    "clutter": {"_target_": "selfmodel.background.composited.ProceduralBackground", "families": "mixed"},
    "scene": {"_target_": "selfmodel.background.scene.SceneBackground", "families": "mixed", "camera_jitter": "none"},
    "scene_recording": {"_target_": "selfmodel.background.scene.SceneBackground", "families": "mixed",
                        "camera_jitter": "none", "recording_frames": 2000, "shared_scene": True},
}
DENOISE = {"none": "selfmodel.denoise.Identity", "auto": "selfmodel.denoise.detect.AutoDenoiser",
           "median": "selfmodel.denoise.Median"}
SEGMENT = {"color": "selfmodel.segment.color.ColorThresholdSegmenter",
           "learned": "selfmodel.segment.learned.LearnedSegmenter"}


def write_job(
    job_dir: Path,
    *,
    noise: str = "none",
    level: float | None = None,
    background: str = "white",
    denoise: str = "none",
    segment: str = "color",
    model: str = "ffksm",
    seed: int = 0,
    pipeline: str | None = None,
    pipeline_in_overrides: bool = True,
    metrics: dict | None = None,
    error: str | None = None,
    hydra_choices: bool = True,
    extra_overrides: tuple[str, ...] = (),
    camera: str | None = None,
    per_pose: dict | None = None,
) -> Path:
    """One job folder: config_resolved.yaml, .hydra/{overrides,hydra,config}.yaml and metrics.json or
    error.json (neither when both are None: a job that never finished); ``per_pose`` ({column: values}) also
    writes test_per_pose.csv, and each column's mean becomes its ``test/<column>`` in metrics.json."""
    noise_node = dict(NOISE[noise])
    level_key = {"blur": "sigma", "sp": "p", "gauss": "sigma"}.get(noise)
    if level is not None and level_key:
        noise_node[level_key] = level
    cfg = {
        "data": {"_target_": "selfmodel.data.sim.SimDataModule", "variant": "intact", "resolution": 32},
        "model": {"kind": model},
        "noise": noise_node,
        "background": dict(BACKGROUND[background]) | ({} if camera is None else {"camera_jitter": camera}),
        "denoise": {"_target_": DENOISE[denoise]},
        "segment": {"_target_": SEGMENT[segment], "threshold": 0.35},
        "seed": seed,
        "paths": {"output_dir": str(job_dir)},
    }
    overrides = [f"noise={noise}"]
    if level is not None and level_key:
        overrides.append(f"noise.{level_key}={level}")
    if seed:
        overrides.append(f"seed={seed}")
    if pipeline is not None:
        if pipeline_in_overrides:
            overrides.append(f"pipeline={pipeline}")
        else:
            cfg["pipeline_name"] = pipeline
    overrides.extend(extra_overrides)
    hydra_dir = job_dir / ".hydra"
    hydra_dir.mkdir(parents=True)
    (hydra_dir / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    (hydra_dir / "config.yaml").write_text(yaml.safe_dump(cfg))
    if hydra_choices:
        choices = {"noise": noise, "background": background, "denoise": denoise, "segment": segment,
                   "model": model, "data": "sim", "pipeline": None, "experiment": None}
        (hydra_dir / "hydra.yaml").write_text(yaml.safe_dump({"hydra": {"runtime": {"choices": choices}}}))
    (job_dir / "config_resolved.yaml").write_text(yaml.safe_dump(cfg))
    if per_pose is not None:
        write_per_pose(job_dir, per_pose)
        means = {f"test/{k}": float(np.nanmean(v)) for k, v in per_pose.items()}
        metrics = {**(metrics or {}), **means}
    if metrics is not None:
        (job_dir / "metrics.json").write_text(json.dumps(metrics))
    if error is not None:
        record = {"error": error, "type": "RuntimeError", "traceback": "Traceback ...\nRuntimeError: x"}
        (job_dir / "error.json").write_text(json.dumps(record))
    return job_dir


def ffksm_metrics(mse: float, nn: float = 0.010, rand: float = 0.030, **more: float) -> dict:
    return {"test/mask_mse": mse, "test/nn_mask_mse": nn, "test/random_mask_mse": rand,
            "test/mask_mse_ratio_nn": mse / nn, "test/iou": 0.8, "test/f1": 0.88,
            "test/train_mask_iou": more.pop("train_mask_iou", 1.0), "time/total_s": 12.0, **more}


SEGMENTER_METRICS = {
    "test/iou": 0.81, "test/f1": 0.89, "test/color_iou": 0.31, "test/color_f1": 0.45,
    "test/photos/clean/iou": 0.69, "test/photos/clean/f1": 0.81,
    "test/photos/clean/color_iou": 0.19, "test/photos/clean/color_f1": 0.32,
    "test/clutter_unseen/sp/iou": 0.67, "test/clutter_unseen/sp/f1": 0.80,
    "test/clutter_unseen/sp/color_iou": 0.16, "test/clutter_unseen/sp/color_f1": 0.27,
}


def paper_sweep(root: Path) -> Path:
    """Six jobs: FFKSM and ours on clean and sp 0.1 images, one failed blur job, one segmenter job.

    Known answers: ffksm 0.0050 clean -> 0.0200 at sp 0.1 (4x), ours 0.0048 -> 0.0054 (1.125x).
    """
    sweep = root / "multirun" / "2026-01-01_00-00-00"
    write_job(sweep / "0", noise="none", pipeline="ffksm", metrics=ffksm_metrics(0.0050))
    write_job(sweep / "1", noise="sp", level=0.1, pipeline="ffksm",
              metrics=ffksm_metrics(0.0200, nn=0.030, rand=0.060, train_mask_iou=0.26))
    write_job(sweep / "2", noise="none", pipeline="ours", denoise="auto", segment="learned",
              metrics=ffksm_metrics(0.0048, **{"task/trajectory_error_m": 0.012}))
    write_job(sweep / "3", noise="sp", level=0.1, pipeline="ours", denoise="auto", segment="learned",
              metrics=ffksm_metrics(0.0054, train_mask_iou=0.93, **{"task/trajectory_error_m": 0.015}))
    write_job(sweep / "4", noise="blur", level=2.0, pipeline="ours", denoise="auto", segment="learned",
              error="CUDA out of memory\nsecond line")
    write_job(sweep / "5", noise="random", background="clutter", model="segmenter", metrics=SEGMENTER_METRICS,
              hydra_choices=False)
    (sweep / "multirun.yaml").write_text("hydra: {}\n")
    return sweep
