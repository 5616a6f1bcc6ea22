"""Score a trained self-model on the test poses: mask MSE beside the NN and random baselines, 3-D morphology,
the end-effector, and pictures.

Two scoring protocols. The first (``test/mask_mse`` and the baselines beside it) is against the simulator's clean
ground truth, whatever the pipeline saw. The second (``test/mask_mse_vs_pipeline``, ``test/nn_mask_mse_vs_pipeline``,
``test/random_mask_mse_vs_pipeline``) is against the masks the job's own pipeline makes from the corrupted test
images, as a study without ground truth would score: it charges a model for disagreeing with its own noisy masks.
Every pose's errors go to ``test_per_pose.csv`` and a few example frames to ``test_examples.npz``
(:mod:`selfmodel.ffksm.per_pose`), for the report's intervals and mask grids.

The truth is the links' whole silhouette: what a self-model predicts is its body, so an object standing in
front of the arm in a scene (``background=scene``) changes the image the pipeline segments, not the answer.
Where the test frames can hide part of the links, the scores against their visible pixels are reported
beside it (``test/visible_mask_mse``, ``test/visible_iou``, ``test/visible_f1``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from rich.progress import track

from selfmodel.base.checks import dataclass_settings
from selfmodel.ffksm import figures
from selfmodel.ffksm.module import FFKSMModule
from selfmodel.ffksm.occupancy import OccupancyGrid, ScoringOccupancy, reference_poses
from selfmodel.ffksm.per_pose import write_examples, write_per_pose
from selfmodel.ffksm.recording_loop import segment_training_recordings, uses_recordings
from selfmodel.ffksm.render import alpha_from_density
from selfmodel.ffksm.tip import chain_tip, field_occupancy
from selfmodel.metrics.mask import mask_f1, mask_iou, mask_mse
from selfmodel.metrics.shape import chamfer_l2, links_occupancy, voxel_grid, voxel_iou


@torch.no_grad()
def pipeline_masks(
    module: FFKSMModule, loader, training_split: bool = False
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The masks the pipeline makes for every frame of ``loader`` (what the self-model learned from).

    ``training_split``: ``loader`` is over the training split (epoch 0), so masks kept during training are
    reused rather than made again.

    Returns:
        q (N, 4), pipeline masks (N, 1, H, W) bool, ground-truth masks (N, 1, H, W) bool.
    """
    qs, masks, gts = [], [], []
    for batch in loader:
        qs.append(batch["q"])
        masks.append(module.masks_from_images(batch, training_split=training_split).bool())
        gts.append(batch["mask"].bool())
    return torch.cat(qs), torch.cat(masks), torch.cat(gts)


@torch.no_grad()
def test_pipeline_masks(
    module: FFKSMModule, loader, n_images: int = 0, recordings: np.ndarray | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """The masks the pipeline makes from the corrupted test images of ``loader`` (the second scoring
    protocol's reference), and the first ``n_images`` of those images. With ``recordings`` ((N,) the test
    frames' recording ids) and a pipeline that segments recordings, each recording's test frames are segmented
    as a whole, as its training frames were, and everything comes in index order; otherwise frame by frame, in
    the loader's order.

    Returns:
        masks (N, 1, H, W) bool, images (min(n_images, N), C, H, W) in [0, 1].
    """
    whole = recordings is not None and module.pipeline.segments_recordings
    masks, images, index, kept = [], [], [], 0
    for batch in loader:
        if whole:
            images.append(batch["image"])
            index.append(torch.as_tensor(batch["index"]).long())
            continue
        masks.append(module.masks_from_images(batch).bool())
        if kept < n_images:
            images.append(batch["image"][: n_images - kept])
            kept += len(images[-1])
    if whole:
        index = torch.cat(index)
        order = torch.argsort(index)
        frames, index = torch.cat(images)[order], index[order]
        ids = torch.as_tensor(np.asarray(recordings)).long()[index]
        return module.pipeline.segment_recordings(frames.to(module.device), ids) > 0.5, frames[:n_images]
    first = torch.cat(images) if images else torch.zeros(0)
    return torch.cat(masks), first


def training_masks(module: FFKSMModule, datamodule) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The pipeline's masks of every training frame (the nearest-neighbour baseline's masks), like
    :func:`pipeline_masks` over the training split; when the self-model's memo kept all of them (a frozen
    pipeline after a training run that saw every frame of epoch 0), taken from it and the renders without
    making a single image. Training frames in recordings, scored apart from the run that trained on them, get
    each recording's first-round masks (segmented as a whole, no prior).

    Returns:
        q (N, J), pipeline masks (N, 1, H, W) bool, ground-truth masks (N, 1, H, W) bool.
    """
    q, gt, _ = datamodule.split_truth("train")
    kept = None if module.train_pipeline else module.train_masks.first(len(q))
    if kept is not None and kept.shape[1:] == gt.shape[1:]:
        return q, kept, gt.bool()
    if uses_recordings(module, datamodule):  # scored apart from its training: each recording's first-round masks
        segment_training_recordings(module, datamodule, with_prior=False)
        kept = module.train_masks.first(len(q))
        if kept is not None:
            return q, kept, gt.bool()
    return pipeline_masks(module, datamodule.loader("train", batch_size=256), training_split=True)


def nearest_pose_indices(train_q: torch.Tensor, test_q: torch.Tensor) -> torch.Tensor:
    """For each test pose, the index of the closest training pose in joint space (Euclidean)."""
    return torch.cdist(test_q, train_q).argmin(dim=1)


@torch.no_grad()
def predicted_occupancy(
    module: FFKSMModule, q: torch.Tensor, points: torch.Tensor, threshold: float,
    occupancy: OccupancyGrid | None = None,
) -> torch.Tensor:
    """Which of ``points`` (N, 3) the field says are inside the body at pose ``q`` (4,): alpha > threshold.

    With ``occupancy`` (the scoring grid of this field) the field is evaluated only at points in cells the
    grid calls occupied; the others are empty (the grid marks every cell where alpha >= its threshold, far
    below ``threshold``, at a reference pose, dilated)."""
    act = module.renderer.activation
    if occupancy is None:
        occ = []
        for s in range(0, len(points), 200_000):
            sigma, _ = module.field(points[None, s : s + 200_000], q[None])
            occ.append(alpha_from_density(sigma[0], activation=act) > threshold)
        return torch.cat(occ)
    frame = module.field.query_points(points[None], q[None])[0]
    where = occupancy(frame).nonzero()[:, 0]
    occ = torch.zeros(len(points), dtype=torch.bool)
    for s in range(0, len(where), 200_000):
        part = where[s : s + 200_000]
        sigma, _ = module.field.forward_points(frame[part], torch.zeros(len(part), dtype=torch.long), q[None])
        occ[part] = alpha_from_density(sigma, activation=act) > threshold
    return occ


def evaluate_morphology(
    module: FFKSMModule, datamodule, q: torch.Tensor, ee: torch.Tensor, ecfg, occupancy: OccupancyGrid | None = None
) -> tuple[dict, list, dict]:
    """3-D errors on the first ``n_3d_poses`` test poses (needs the simulator's ground truth); ``occupancy``:
    the scoring grid (:func:`predicted_occupancy`). Returns the ``test/...`` means, up to two example bodies
    and the per-pose values ({"chamfer_l2": [...], "point_mse": ..., "voxel_iou": ..., "ee_error_m": ...})."""
    sim = datamodule.simulator
    radius = float(datamodule.workspace_radius)
    grid = voxel_grid(radius, int(ecfg.voxel_resolution))
    rows = {"chamfer_l2": [], "point_mse": [], "voxel_iou": [], "ee_error_m": [], "ee_farthest_error_m": [],
            "empty": []}
    examples = []
    n = min(int(ecfg.n_3d_poses), len(q))
    body = field_occupancy(module.field, module.renderer.activation, float(ecfg.density_threshold), occupancy)
    limits = torch.tensor(np.array(sim.joint_limits), dtype=torch.float32)
    spacing = 2 * radius / int(ecfg.voxel_resolution)
    in_ball = grid[grid.norm(dim=1) <= radius + spacing]  # the tip's grid: only the workspace can hold the arm
    for k in track(range(n), description="3-D morphology", transient=True):
        qk = q[k]
        occ = predicted_occupancy(module, qk, grid, float(ecfg.density_threshold), occupancy)
        gt_occ = torch.from_numpy(links_occupancy(sim, qk.numpy(), grid.numpy()))
        surface = torch.from_numpy(sim.surface_points(qk.numpy(), int(ecfg.n_surface_points), rng=k))
        pred_pts = grid[occ]
        chamfer, point_mse = chamfer_l2(pred_pts, surface)
        rows["chamfer_l2"].append(chamfer)
        rows["point_mse"].append(point_mse)
        rows["voxel_iou"].append(voxel_iou(occ, gt_occ))
        rows["empty"].append(float(len(pred_pts) == 0))
        # The predicted end-effector: the tip of the chain (selfmodel.ffksm.tip); beside it the occupied point
        # farthest from the shoulder (the origin).
        tip = chain_tip(body, qk, in_ball, spacing, limits).tip
        farthest = pred_pts[pred_pts.norm(dim=1).argmax()] if len(pred_pts) else torch.zeros(3)
        rows["ee_error_m"].append(float((tip - ee[k]).norm()))
        rows["ee_farthest_error_m"].append(float((farthest - ee[k]).norm()))
        if k < 2:
            examples.append((pred_pts.numpy(), surface.numpy()))
    out = {f"test/{key}": float(np.mean(v)) for key, v in rows.items() if key != "empty"}
    out["test/empty_prediction_frac"] = float(np.mean(rows["empty"]))
    out["test/n_3d_poses"] = n
    out["test/ee_reach_m"] = float(ee[:n].norm(dim=1).max())  # the true tip's largest distance from the shoulder
    per_pose = {key: v for key, v in rows.items() if key != "empty"}
    return out, examples, per_pose


def scoring_occupancy(cfg, module: FFKSMModule) -> ScoringOccupancy:
    """The scoring grid's settings: the run's ``model.module.occupancy.scoring`` (also when the model comes from
    a checkpoint, whose own settings were for its training run), else the module's."""
    node = OmegaConf.select(cfg, "model.module.occupancy.scoring")
    if node is None:
        return module.occupancy.scoring
    given = dataclass_settings(ScoringOccupancy, OmegaConf.to_container(node, resolve=True),
                               "model.module.occupancy.scoring", "a scoring occupancy setting")
    return ScoringOccupancy(**given)


def evaluate_ffksm(module: FFKSMModule, datamodule, out_dir: Path, cfg) -> dict:
    """All test metrics of the self-model, pictures into ``out_dir``; returns flat ``test/...`` keys (the
    downstream tasks follow, run by the model kind: ``selfmodel.model_kinds``)."""
    out_dir = Path(out_dir)
    module.eval()
    ecfg = cfg.model.evaluation
    train_q, train_masks, train_gt = training_masks(module, datamodule)
    q, gt, ee = datamodule.split_truth("test", mask="body")  # the clean truth: no test image is made
    occupancy = None
    grid = scoring_occupancy(cfg, module)
    if grid.enabled:  # empty-space skipping (selfmodel.ffksm.occupancy)
        occupancy = module.occupancy_grid(reference_poses(q, grid.poses), grid.resolution, grid.threshold,
                                          grid.dilation)
    step = int(getattr(datamodule, "eval_batch_size", 32))
    preds = [
        module.render_images(q[s : s + step], occupancy=occupancy)
        for s in track(range(0, len(q), step), description="rendering test poses", transient=True)
    ]
    pred = torch.cat(preds)
    nn_idx = nearest_pose_indices(train_q, q)
    g = torch.Generator().manual_seed(int(cfg.seed))
    rand_idx = torch.randint(0, len(train_q), (len(q),), generator=g)
    n_pic = int(ecfg.n_picture_poses)
    # the second protocol's reference: the pipeline's masks of the corrupted test images
    recordings = getattr(datamodule, "recordings", None)
    test_masks, images = test_pipeline_masks(module, datamodule.loader("test", batch_size=step), n_pic,
                                             None if recordings is None else recordings("test"))
    per_pose = {
        "mask_mse": mask_mse(pred, gt),
        "nn_mask_mse": mask_mse(train_masks[nn_idx].float(), gt),
        "random_mask_mse": mask_mse(train_masks[rand_idx].float(), gt),
        "mask_mse_vs_pipeline": mask_mse(pred, test_masks),
        "nn_mask_mse_vs_pipeline": mask_mse(train_masks[nn_idx].float(), test_masks),
        "random_mask_mse_vs_pipeline": mask_mse(train_masks[rand_idx].float(), test_masks),
    }
    mse, nn_mse, pipe_mse = per_pose["mask_mse"], per_pose["nn_mask_mse"], per_pose["mask_mse_vs_pipeline"]
    metrics = {
        "test/mask_mse": float(mse.mean()),
        "test/mask_mse_std": float(mse.std()),
        "test/nn_mask_mse": float(nn_mse.mean()),
        "test/random_mask_mse": float(per_pose["random_mask_mse"].mean()),
        "test/mask_mse_ratio_nn": float(mse.mean() / nn_mse.mean().clamp_min(1e-12)),
        "test/mask_mse_vs_pipeline": float(pipe_mse.mean()),
        "test/nn_mask_mse_vs_pipeline": float(per_pose["nn_mask_mse_vs_pipeline"].mean()),
        "test/random_mask_mse_vs_pipeline": float(per_pose["random_mask_mse_vs_pipeline"].mean()),
        "test/mask_mse_ratio_nn_vs_pipeline": float(
            pipe_mse.mean() / per_pose["nn_mask_mse_vs_pipeline"].mean().clamp_min(1e-12)),
        "test/iou": float(mask_iou(pred, gt)),
        "test/f1": float(mask_f1(pred, gt)),
        # How good the masks the self-model learned from were (1.0 on a white background without noise).
        "test/train_mask_iou": float(mask_iou(train_masks.float(), train_gt.float())),
        # ... and the pipeline's masks of the test images, the second protocol's reference
        "test/test_mask_iou": float(mask_iou(test_masks.float(), gt)),
        "test/robot_pixel_frac": float(gt.mean()),
        **{f"train/round{k}_mask_iou": v for k, v in enumerate(getattr(module, "round_ious", [])) if v is not None},
        "test/n_poses": len(q),
    }
    if datamodule.has_occlusion("test"):
        visible = datamodule.split_truth("test", mask="visible")[1]
        per_pose["visible_mask_mse"] = mask_mse(pred, visible)
        metrics["test/visible_mask_mse"] = float(per_pose["visible_mask_mse"].mean())
        metrics["test/visible_iou"] = float(mask_iou(pred, visible))
        metrics["test/visible_f1"] = float(mask_f1(pred, visible))
    examples = []
    if hasattr(datamodule, "simulator") and np.isfinite(ee.numpy()).all() and int(ecfg.n_3d_poses) > 0:
        morph, examples, per_pose_3d = evaluate_morphology(module, datamodule, q, ee, ecfg, occupancy)
        metrics.update(morph)
        per_pose.update(per_pose_3d)
    write_per_pose(out_dir, {k: torch.as_tensor(v).numpy() for k, v in per_pose.items()})
    if len(images):
        shown = len(images)
        write_examples(out_dir, (images.permute(0, 2, 3, 1).clamp(0, 1) * 255).round().to(torch.uint8).numpy(),
                       test_masks[:shown, 0].numpy(), gt[:shown, 0].bool().numpy(), pred[:shown, 0].numpy())
    if n_pic > 0:  # 0: no picture
        figures.mask_grid(gt[:n_pic], pred[:n_pic], out_dir / "test_masks.png")
    if examples:
        figures.body_scatter(examples, out_dir / "test_body_3d.png")
    figures.training_curves(out_dir, out_dir / "training_curves.png")
    return metrics
