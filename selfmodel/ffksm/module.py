"""The FFKSM self-model as a LightningModule: learns q -> silhouette from the masks the pipeline produces."""

from __future__ import annotations

from dataclasses import replace

import lightning as L
import torch

from selfmodel.base.checks import dataclass_settings
from selfmodel.ffksm.convention import check_convention
from selfmodel.ffksm.field import FFKSMField
from selfmodel.ffksm.images import render_silhouettes
from selfmodel.ffksm.memo import MaskMemo
from selfmodel.ffksm.occupancy import Occupancy, OccupancyGrid, occupancy_grid, reference_poses
from selfmodel.ffksm.recording_loop import RecordingRounds, segment_training_recordings, uses_recordings
from selfmodel.ffksm.render import SilhouetteRenderer
from selfmodel.ffksm.samplers import SphereSampler, sample_pixels
from selfmodel.ffksm.static import composite_static, constant_pixels
from selfmodel.metrics.mask import mask_mse
from selfmodel.pipeline import MaskPipeline
from selfmodel.training.schedule import adam_with_budget_decay, budget_progress
from sim.camera import CameraSpec
from sim.camera_file import camera_from_mapping

EMPTY_SIGMA = -1e4  # the raw density of a skipped sample: relu and softplus give exactly 0 (float32)
SAMPLINGS = ("uniform", "occupied")


class FFKSMModule(L.LightningModule):
    """Trains the FFKSM field on batches of (q, image) across many poses.

    Each step draws ``rays_per_image`` rays from each of the batch's poses: a ``focus_fraction`` of them from
    the mask dilated by ``focus_dilation`` px (``focus_region=edge``: from the band within ``focus_dilation`` px
    of its edge) and the rest uniform, importance-weighted so that the loss is an
    unbiased estimate of the full-image pixel MSE. The first ``warmup_steps`` use unweighted, robot-biased rays
    from the central crop (the FFKSM centre-crop warm-up), which with the positive density bias keeps the model
    from collapsing to all black; a monitor re-arms the density bias if it collapses anyway.

    Args:
        camera: the camera the frames were taken with, as a camera-YAML mapping
            (:func:`sim.camera_file.camera_to_mapping`); None: FFKSM's camera. Its rays are the pixels' rays.
        field: ``FFKSMField`` arguments.
        renderer: ``num_samples`` and ``workspace_radius`` (the :class:`SphereSampler` along each ray), the
            rest :class:`SilhouetteRenderer` arguments (how the samples are composited).
        pipeline: the image-to-mask path (denoiser, segmenter); not trained unless ``train_pipeline``.
        static_threshold: pixels on in at least this share of the first ``prepare_frames`` training masks
            are static parts (a base), predicted directly (``selfmodel.ffksm.static``), where the data module
            says its masks hold one (``static_in_mask``); None: never.
        prepare_frames: training frames read before training for the static parts and, with
            ``field.virtual_frame_prior=auto`` on data without kinematics, the joint-convention check
            (``selfmodel.ffksm.convention``, on the first ``convention_frames``).
        occupancy: empty-space skipping in training, :class:`~selfmodel.ffksm.occupancy.Occupancy`
            fields (``start`` None: ``warmup_steps``); None: off.
        recording_rounds: shares of the training budget at which the training recordings are segmented again
            with this self-model's silhouettes as the segmenter's prior (:mod:`selfmodel.ffksm.recording_loop`;
            only with a pipeline that segments recordings and data that has them).
        render_chunk_points: samples per field call when rendering whole images (scoring, validation,
            grids). 100,000 keeps each temporary (samples x width floats) under glibc's 32 MB mmap threshold:
            larger ones are mapped and unmapped per call, and their page faults cost as much system time as
            the field's arithmetic (measured in docs/architecture.md, "Scoring speed").
    """

    def __init__(
        self,
        camera: dict | None = None,
        field: dict | None = None,
        renderer: dict | None = None,
        rays_per_image: int = 256,
        focus_fraction: float = 0.5,
        focus_dilation: int = 4,
        focus_region: str = "mask",
        warmup_steps: int = 200,
        warmup_crop: float = 0.5,
        lr: float = 3e-3,
        lr_final: float = 1e-4,
        decay_steps: int = 3000,
        collapse_patience: int = 50,
        render_chunk_points: int = 100_000,
        eval_coarse_to_fine: bool = True,
        coarse_threshold: float = 0.02,
        coarse_dilation: int = 3,
        pipeline: MaskPipeline | None = None,
        train_pipeline: bool = False,
        seed: int = 0,
        static_threshold: float | None = 0.95,
        prepare_frames: int = 512,
        convention_frames: int = 256,
        occupancy: dict | None = None,
        recording_rounds: list[float] | None = None,
    ) -> None:
        super().__init__()
        if not 0.0 <= focus_fraction <= 1.0:
            raise ValueError(f"model.focus_fraction must be in [0, 1], got {focus_fraction}")
        if focus_region not in ("mask", "edge"):
            raise ValueError(f"model.module.focus_region must be mask or edge, got {focus_region!r}")
        if rays_per_image < 1:
            raise ValueError(f"model.rays_per_image must be >= 1, got {rays_per_image}")
        self.save_hyperparameters(ignore=["pipeline"])
        occ = Occupancy(**dataclass_settings(Occupancy, occupancy, "model.module.occupancy", "an occupancy setting"))
        self.occupancy = occ if occ.start is not None else replace(occ, start=warmup_steps)
        self.rounds = RecordingRounds(recording_rounds)
        self.round_ious: list[float | None] = []  # the training masks' IoU per round of the recording loop
        sampling = (renderer or {}).get("sampling", "uniform")
        if sampling == "occupied" and not occ.enabled:
            raise ValueError("model.module.renderer.sampling=occupied places the samples with the training grid: "
                             "it needs model.module.occupancy.enabled=true")
        self.cam = CameraSpec() if camera is None else camera_from_mapping(camera, "model.module.camera")
        self.field = FFKSMField(**(field or {}))
        composite = dict(renderer or {})
        self.sampling = composite.pop("sampling", "uniform")
        if self.sampling not in SAMPLINGS:
            raise ValueError(f"model.module.renderer.sampling must be one of {SAMPLINGS}, got {self.sampling!r}")
        self.sampler = SphereSampler(
            composite.pop("num_samples", 24), composite.pop("workspace_radius", 0.35), self.cam.near, self.cam.far,
            composite.pop("march_steps", 64),
        )
        self.renderer = SilhouetteRenderer(**composite)
        if self.sampling == "occupied" and self.renderer.mode == "nerf":
            raise ValueError("model.module.renderer.sampling=occupied needs renderer.mode=ffksm or max (the nerf "
                             "mode's sample spacing enters its opacity); use sampling=uniform")
        self.pipeline = pipeline if pipeline is not None else MaskPipeline()
        self.train_pipeline = train_pipeline
        origins, dirs = self.cam.rays()
        self.register_buffer("ray_origins", origins, persistent=False)
        self.register_buffer("ray_dirs", dirs, persistent=False)
        self.register_buffer("centre_region", self._centre_region(warmup_crop), persistent=False)
        self._generator: torch.Generator | None = None
        self._low_steps = 0
        self.train_masks = MaskMemo()  # the pipeline's masks of training frames (not in checkpoints)
        # remade from the field while training: held in a dict, outside the module tree, so that it is never
        # saved (a resumed run has none until its next step makes one)
        self._grid_holder: dict[str, OccupancyGrid] = {}
        self._recent_q: torch.Tensor | None = None

    # -- helpers -------------------------------------------------------------------------------------------
    def _centre_region(self, crop: float) -> torch.Tensor:
        h, w = self.cam.height, self.cam.width
        ch, cw = max(1, int(round(h * crop))), max(1, int(round(w * crop)))
        region = torch.zeros(h, w, dtype=torch.bool)
        region[(h - ch) // 2 : (h - ch) // 2 + ch, (w - cw) // 2 : (w - cw) // 2 + cw] = True
        return region.flatten()

    @property
    def generator(self) -> torch.Generator:
        if self._generator is None:
            self._generator = torch.Generator(device=self.device).manual_seed(self.hparams.seed)
        return self._generator

    def masks_from_images(self, batch: dict, training_split: bool = False) -> torch.Tensor:
        """The pipeline's masks for a batch (what the self-model learns from).

        ``training_split``: the batch holds training frames, whose masks a frozen pipeline keeps in
        ``train_masks`` (a trained pipeline changes its masks, so then nothing is kept).
        """
        with torch.set_grad_enabled(self.train_pipeline and self.training):
            if training_split and not self.train_pipeline:
                return self.train_masks.masks(batch, self.pipeline)
            return self.pipeline(batch["image"], batch.get("reference"))

    def render_rays(
        self,
        q: torch.Tensor,
        idx: torch.Tensor,
        jitter: bool,
        occupancy: OccupancyGrid | None = None,
        keep_rays: torch.Tensor | None = None,
        fallback: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Silhouette values at pixel indices ``idx`` (P, R) of poses ``q`` (P, n_joints), static parts on.

        Jittered renders are training renders, saturated as the renderer's ``train_clamp`` says. With
        ``occupancy`` (a grid of this field, :mod:`selfmodel.ffksm.occupancy`) the field is evaluated only at
        samples the grid calls occupied, and at every sample of the rays where ``keep_rays`` (P, R) bool is
        True; the others get zero density (they add nothing to the pixel). With ``renderer.sampling=occupied``
        the grid also places the samples: each ray's depths are spread over its occupied cells
        (:func:`selfmodel.ffksm.samplers.occupied_depths`), a ray with none is 0, except the ``fallback``
        (P, R) rays, which keep uniform depths over the whole workspace.
        """
        occupied = None
        if occupancy is not None and self.sampling == "occupied":
            def occupied(points: torch.Tensor) -> torch.Tensor:
                frame = self.field.query_points(points.reshape(len(q), -1, 3), q)
                return occupancy(frame).reshape(points.shape[:-1])

        samples = self.sampler(
            self.ray_origins[idx], self.ray_dirs[idx], generator=self.generator if jitter else None, jitter=jitter,
            occupied=occupied, fallback=fallback,
        )
        if samples.empty:  # no ray meets the workspace: all 0, the field is not evaluated
            pred = samples.scatter(None)
            return composite_static(pred, self.field.static.at(idx)) if self.field.static.known else pred
        p, r_max, s, _ = samples.points.shape
        points = samples.points.reshape(p, r_max * s, 3)
        if occupancy is None:
            sigma, vis = self.field(points, q)
        elif occupied is not None:  # the samples lie in occupied cells already (or on a fallback ray)
            sigma, vis = self._field_where_occupied(points, q, samples.valid, None, samples.valid)
        else:
            whole = None if keep_rays is None else samples.valid & torch.gather(keep_rays, 1, samples.order)
            sigma, vis = self._field_where_occupied(points, q, samples.valid, occupancy, whole)
        pix = self.renderer(sigma.reshape(p, r_max, s), vis.reshape(p, r_max, s), samples.depths, training=jitter)
        pred = samples.scatter(pix)
        return composite_static(pred, self.field.static.at(idx)) if self.field.static.known else pred

    def _field_where_occupied(
        self,
        points: torch.Tensor,
        q: torch.Tensor,
        valid: torch.Tensor,
        occupancy: OccupancyGrid | None,
        whole: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The field's (sigma, vis) (P, N) at world ``points`` (P, N, 3), evaluated only where ``occupancy``
        (in the field's own frame; None: everywhere) may be dense and the ray is real (``valid`` (P, r_max),
        N = r_max * S), and at every sample of the rays where ``whole`` (P, r_max) is True; elsewhere sigma =
        EMPTY_SIGMA (zero density under relu and softplus) and vis = 0. The kept samples of all poses go through
        the field in one call (:meth:`FFKSMField.forward_points`)."""
        p, n, _ = points.shape
        per_ray = n // valid.shape[1]
        frame = self.field.query_points(points, q)
        if occupancy is None:  # only the rays' validity decides
            keep = valid.repeat_interleave(per_ray, dim=1)
        else:
            keep = occupancy(frame)
            if whole is not None:
                keep |= whole.repeat_interleave(per_ray, dim=1)
            keep &= valid.repeat_interleave(per_ray, dim=1)
        sigma = points.new_full((p, n), EMPTY_SIGMA)
        vis = points.new_zeros((p, n))
        pose, col = keep.nonzero(as_tuple=True)
        if pose.numel():
            s_k, v_k = self.field.forward_points(frame[pose, col], pose, q)
            sigma = sigma.index_put((pose, col), s_k)
            vis = vis.index_put((pose, col), v_k)
        return sigma, vis

    @torch.no_grad()
    def render_images(
        self, q: torch.Tensor, coarse_to_fine: bool | None = None, occupancy: OccupancyGrid | None = None
    ) -> torch.Tensor:
        """Full silhouettes (P, 1, H, W) for poses ``q``, in chunks of ``render_chunk_points`` samples
        (:func:`selfmodel.ffksm.images.render_silhouettes`).

        With ``coarse_to_fine`` (default: the ``eval_coarse_to_fine`` hyper-parameter) every second pixel of
        every second row is rendered first, then full resolution only within ``coarse_dilation`` px of where
        the coarse pass saw any silhouette (>= ``coarse_threshold``). With ``occupancy`` (a grid
        of this trained field: :func:`selfmodel.ffksm.occupancy.occupancy_grid`) only samples in occupied
        cells are evaluated, and a ray with none is 0 without touching the network.
        """
        hp = self.hparams
        use_c2f = hp.eval_coarse_to_fine if coarse_to_fine is None else coarse_to_fine
        if occupancy is None and self.sampling == "occupied":  # the samples need a grid to lie in
            sc = self.occupancy.scoring
            occupancy = self.occupancy_grid(q, sc.resolution, sc.threshold, sc.dilation)

        def render(q_part: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
            return self.render_rays(q_part, idx, jitter=False, occupancy=occupancy)

        return render_silhouettes(render, q, self.cam.height, self.cam.width,
                                  hp.render_chunk_points // self.sampler.num_samples, use_c2f,
                                  hp.coarse_threshold, hp.coarse_dilation)

    @torch.no_grad()
    def silhouettes_of_poses(self, q: torch.Tensor, chunk: int = 64) -> torch.Tensor:
        """Silhouettes (N, 1, H, W) in [0, 1] for many poses ``q`` (N, n_joints), e.g. a recording's joint angles
        for the recording loop's prior: rendered ``chunk`` at a time, skipping empty space with one occupancy grid
        of the field made at poses spread through ``q`` (``model.module.occupancy.scoring``, as scoring does;
        every sample when it is disabled)."""
        grid = self.occupancy.scoring
        occupancy = None
        if grid.enabled and len(q):
            occupancy = self.occupancy_grid(reference_poses(q, grid.poses), grid.resolution, grid.threshold,
                                            grid.dilation)
        parts = [self.render_images(q[s : s + chunk], occupancy=occupancy) for s in range(0, len(q), chunk)]
        return torch.cat(parts).clamp(0, 1) if parts else q.new_zeros(0, 1, self.cam.height, self.cam.width)

    @torch.no_grad()
    def occupancy_grid(
        self, q_ref: torch.Tensor, resolution: int = 32, threshold: float = 1e-3, dilation: int = 1
    ) -> OccupancyGrid:
        """This field's occupancy grid over the workspace sphere at reference poses ``q_ref`` (K, n_joints)
        (:func:`selfmodel.ffksm.occupancy.occupancy_grid`, with the renderer's density activation)."""
        return occupancy_grid(self.field, q_ref, float(self.sampler.radius), resolution, threshold, dilation,
                              self.renderer.activation, self.hparams.render_chunk_points,
                              visibility=self.renderer.mode != "nerf")

    # -- training ------------------------------------------------------------------------------------------
    #: state a checkpoint may hold that the module never restores (a training grid saved inside the checkpoint)
    TRANSIENT_STATE = ("_train_grid.",)

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        state = checkpoint.get("state_dict", {})
        for key in [k for k in state if k.startswith(self.TRANSIENT_STATE)]:
            del state[key]

    def on_fit_start(self) -> None:
        self.train_masks.clear()  # its masks are by index: a new fit may be on other frames
        if self._trainer is not None and getattr(self.trainer, "datamodule", None) is not None:
            datamodule = self.trainer.datamodule
            if uses_recordings(self, datamodule):  # the masks of whole recordings, before prepare reads them
                self._resegment(datamodule, with_prior=False)
            self.prepare_from_data(datamodule)

    def on_train_batch_start(self, batch, batch_idx: int) -> None:
        datamodule = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        if (self.rounds.at and datamodule is not None and uses_recordings(self, datamodule)
                and self.rounds.due(self.training_progress(self.global_step))):
            self._resegment(datamodule, with_prior=True)

    def _resegment(self, datamodule, with_prior: bool) -> None:
        iou = segment_training_recordings(self, datamodule, with_prior)
        self.round_ious.append(iou)
        said = "" if iou is None else f": mask IoU {iou:.3f} against the data's masks"
        how = "with the self-model's silhouettes as prior" if with_prior else "from the images alone"
        print(f"recordings segmented, round {len(self.round_ious) - 1} ({how}){said}")

    @torch.no_grad()
    def prepare_from_data(self, datamodule) -> None:
        """Before the first step: find the static pixels and, for an ``auto`` virtual frame, decide it from
        the robot's kinematics (``datamodule.virtual_frame()``) or, without kinematics, by checking the joint
        convention on the training masks. Says what it found. Kept in the field's buffers (checkpoints)."""
        hp, field = self.hparams, self.field
        # Only where the masks hold a part that never moves: on the project's arm, the shoulder is robot in
        # nearly every frame too, and predicting it directly took it out of the 3-D body (voxel IoU 0.45 -> 0.29).
        static_in_mask = bool(getattr(datamodule, "static_in_mask", False))
        need_static = hp.static_threshold is not None and static_in_mask and not field.static.known
        need_vf = field.virtual_frame_mode == "auto" and not bool(field.vf_decided)
        try:
            kinematics = datamodule.virtual_frame() if hasattr(datamodule, "virtual_frame") else None
        except AttributeError:  # a recording: no simulator behind it
            kinematics = None
        check_data = kinematics is None and field.n_joints >= 2 and (need_vf or field.virtual_frame_mode is True)
        if kinematics is not None and need_vf:  # decided without reading a frame
            field.set_virtual_frame(kinematics.axes if kinematics.ok else None)
            verdict = "fits" if kinematics.ok else "does not fit"
            print(f"virtual frame {verdict} the robot's kinematics ({kinematics.reason}): "
                  f"{field.describe_virtual_frame()}")
            need_vf = False
        if not (need_static or need_vf or check_data):
            return
        masks, q = self._first_training_masks(datamodule, hp.prepare_frames)
        if field.static.known:
            static = field.static.pixels
        else:
            static = constant_pixels(masks, hp.static_threshold) if need_static else None
        if need_static:
            field.static.set(static)
            print(f"static parts: {int(static.sum())} pixels are robot in >= {hp.static_threshold:.0%} of "
                  f"{len(masks)} training frames (a base?); predicted directly, the field learns what moves")
        if not check_data:
            return
        found = check_convention(masks[: hp.convention_frames], q[: hp.convention_frames], self.cam,
                                 float(self.sampler.radius), static)
        print(found.summary())
        if need_vf:
            field.set_virtual_frame(found.best.axes if found.decided else None, found.best.joints)
            print(f"self-model: {field.describe_virtual_frame()}")
        elif found.decided and not self._configured_frame_is(found.best):
            print(f"warning: the configured {field.describe_virtual_frame()} is not the one the data fits; "
                  f"set {found.best.override()} (or virtual_frame_prior=auto)")

    def _configured_frame_is(self, convention) -> bool:
        axes = torch.tensor(convention.axes, dtype=self.field.vf_axes.dtype, device=self.field.vf_axes.device)
        return self.field.vf_joints.tolist() == list(convention.joints) and torch.allclose(self.field.vf_axes, axes)

    def _first_training_masks(self, datamodule, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The pipeline's masks (N, 1, H, W) and poses (N, J) of the first ``n`` training frames."""
        masks, qs, have = [], [], 0
        for batch in datamodule.loader("train", batch_size=64):
            batch = {k: v.to(self.device) if torch.is_tensor(v) else v for k, v in batch.items()}
            masks.append(self.masks_from_images(batch, training_split=True).float())
            qs.append(batch["q"])
            have += len(batch["q"])
            if have >= n:
                break
        return torch.cat(masks)[:n], torch.cat(qs)[:n]

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        hp = self.hparams
        q = batch["q"]
        masks = self.masks_from_images(batch, training_split=True)
        warm = self.global_step < hp.warmup_steps
        focus = masks
        if self.field.static.known:  # static pixels are predicted exactly: focus the rays on what moves
            focus = masks * (~self.field.static.pixels).to(masks.dtype).reshape(1, 1, *masks.shape[-2:])
        idx, weights = sample_pixels(
            focus,
            hp.rays_per_image,
            focus_fraction=hp.focus_fraction,
            dilation=hp.focus_dilation,
            generator=self.generator,
            weighted=not warm,
            region=self.centre_region if warm else None,
            edge=hp.focus_region == "edge" and not warm,
        )
        target = torch.gather(masks.flatten(1), 1, idx)
        grid = self._training_grid(q, self.global_step)
        keep_rays = target > 0.5 if grid is not None and self.occupancy.keep_robot_rays else None
        fallback = target > 0.5 if grid is not None and self.sampling == "occupied" else None
        pred = self.render_rays(q, idx, jitter=True, occupancy=grid, keep_rays=keep_rays, fallback=fallback)
        loss = (weights * (pred - target) ** 2).mean()
        self._guard_collapse(pred.detach(), target, q, idx)
        self.log("train/loss", loss, prog_bar=True, batch_size=len(q))
        self.log("train/rays_per_step", float(idx.numel()), batch_size=len(q))
        return loss

    def _training_grid(self, q: torch.Tensor, step: int) -> OccupancyGrid | None:
        """The occupancy grid training step ``step`` (poses ``q``) skips empty space with
        (``model.module.occupancy``), or None: remade every ``every`` steps from ``start`` on, at the ``poses``
        most recent training poses."""
        cfg = self.occupancy
        if not cfg.enabled:
            return None
        recent = q.detach() if self._recent_q is None else torch.cat([q.detach(), self._recent_q])
        self._recent_q = recent[: cfg.poses]
        if step < cfg.start:
            return None
        grid = self._grid_holder.get("training")
        if grid is None or (step - cfg.start) % cfg.every == 0:
            grid = self._grid_holder["training"] = self.occupancy_grid(self._recent_q, cfg.resolution, cfg.threshold,
                                                                     cfg.dilation)
            self.log("train/occupied_cells", grid.fraction, batch_size=len(q))
        # A field dense nowhere (collapsed, or not grown yet) gives an empty grid; without keep_robot_rays it would
        # skip every sample, robot rays too, so that nothing could ever grow: then every sample is evaluated.
        if grid.fraction == 0 and not cfg.keep_robot_rays:
            return None
        return grid

    def _guard_collapse(
        self, pred: torch.Tensor, target: torch.Tensor, q: torch.Tensor, idx: torch.Tensor
    ) -> None:
        """Re-arm the density if the model has predicted black on robot rays for ``collapse_patience`` steps.

        A relu density that is negative everywhere has no gradient and never recovers by itself. The guard
        shifts the density output's bias so that the top decile of raw densities along the batch's robot rays
        is slightly positive again: the field keeps its shape, and gradients flow.
        """
        on_robot = target > 0.5
        if not on_robot.any():
            return
        self._low_steps = self._low_steps + 1 if float(pred[on_robot].mean()) < 1e-3 else 0
        if self._low_steps < self.hparams.collapse_patience:
            return
        with torch.no_grad():
            pose, ray = on_robot.nonzero(as_tuple=True)
            keep = torch.randperm(len(pose), generator=self.generator, device=pose.device)[:512]
            pix = idx[pose[keep], ray[keep]]
            o, d = self.ray_origins[pix], self.ray_dirs[pix]
            t = torch.linspace(self.cam.near, self.cam.far, 2 * self.sampler.num_samples, device=o.device)
            pts = o[:, None, :] + d[:, None, :] * t[None, :, None]  # (n, S, 3)
            sigma, _ = self.field(pts, q[pose[keep]])  # each ray as its own "pose" of S points
            shift = 0.05 - float(torch.quantile(sigma.flatten(), 0.9))
            self.field.head[-1].bias[0] += max(shift, 0.05)
        self._low_steps = 0
        self.log("train/collapse_resets", 1.0, reduce_fx="sum")

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        pred = self.render_images(batch["q"])
        masks = self.masks_from_images(batch)
        n = len(batch["q"])
        self.log("val/mask_mse", mask_mse(pred, masks).mean(), prog_bar=True, batch_size=n)
        # the clean truth: the links' whole silhouette where a scene may cover them
        self.log("val/gt_mask_mse", mask_mse(pred, batch.get("body", batch["mask"])).mean(), batch_size=n)

    def configure_optimizers(self):
        hp = self.hparams
        params = list(self.field.parameters())
        if self.train_pipeline:
            params += [p for p in self.pipeline.parameters() if p.requires_grad]
        return adam_with_budget_decay(params, hp.lr, hp.lr_final, self.training_progress)

    def training_progress(self, step: int) -> float:
        """Share of the training budget spent, in [0, 1]: steps against ``decay_steps`` or, when the trainer
        has a time limit, time against it, whichever is further (:func:`selfmodel.training.schedule.budget_progress`).
        The learning rate decays exponentially from ``lr`` to ``lr_final`` over it, so a time-boxed run ends at
        its low rate however fast the machine is."""
        return budget_progress(self._trainer, step, self.hparams.decay_steps)
