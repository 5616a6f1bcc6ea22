"""The learned segmenter as a LightningModule (``model=segmenter``).

Trained on the sample dict of ``selfmodel.data`` (``image``, ``mask``; ``reference`` with the motion cue):
per-pixel cross-entropy over (background, robot), plus an optional soft-Dice term on the robot class because
the robot covers only ~2-3 % of the pixels. Adam with an exponential learning-rate decay over the training
budget (steps or, when the trainer is time-boxed, wall time, whichever is further). The module itself is a
segmenter: ``forward(image, reference=None) -> (B, 1, H, W)`` mask in {0, 1} (argmax of the logits).

:meth:`SegmenterModule.set_input_denoiser` makes training and validation see their inputs after a denoiser
(the pipeline runs ``denoise=auto`` before the segmenter, so the network learns on what it will be given).
"""

from __future__ import annotations

import lightning as L
import torch
import torch.nn.functional as F

from selfmodel.metrics.mask import confusion_counts, iou_f1
from selfmodel.segment.net import NET_KEYS, OPTIONAL_NET_KEYS, SegmenterNet, logits_to_mask, net_kwargs
from selfmodel.segment.prior import perturbed_prior
from selfmodel.training.schedule import adam_with_budget_decay, budget_progress


def lovasz_hinge(margin: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Lovász hinge (Berman et al., CVPR 2018): a convex surrogate of 1 - IoU of the robot class, per image.

    Args:
        margin: (B, H, W) robot logit minus background logit; mask: (B, H, W) in {0, 1}.

    Returns:
        scalar, the mean over images of the Lovász extension of the Jaccard loss at the hinge errors
        ``relu(1 - margin * (2 mask - 1))``. With margins of exactly +-1 it is 2 (1 - IoU) of the signs.

    Example:
        >>> m = torch.tensor([[[1.0, -1.0], [-1.0, 1.0]]]); t = torch.tensor([[[1.0, 1.0], [0.0, 0.0]]])
        >>> round(float(lovasz_hinge(m, t)), 4)  # prediction {0, 3}, truth {0, 1}: IoU 1/3, 2 (1 - 1/3)
        1.3333
    """
    b = margin.shape[0]
    m, t = margin.reshape(b, -1), mask.reshape(b, -1).to(margin.dtype)
    errors = 1.0 - m * (2.0 * t - 1.0)
    errors, order = errors.sort(dim=1, descending=True)
    gt = t.gather(1, order)
    total = gt.sum(1, keepdim=True)
    jaccard = 1.0 - (total - gt.cumsum(1)) / (total + (1.0 - gt).cumsum(1))
    grad = torch.cat([jaccard[:, :1], jaccard[:, 1:] - jaccard[:, :-1]], dim=1)
    return (F.relu(errors) * grad.detach()).sum(1).mean()


def segmentation_loss(
    logits: torch.Tensor,
    mask: torch.Tensor,
    robot_weight: float = 1.0,
    dice_weight: float = 1.0,
    lovasz_weight: float = 0.0,
) -> torch.Tensor:
    """Cross-entropy (robot class weighted by ``robot_weight``) + ``dice_weight`` * (1 - soft Dice)
    + ``lovasz_weight`` * the Lovász hinge of the robot class (:func:`lovasz_hinge`).

    Args:
        logits: (B, 2, H, W); mask: (B, 1, H, W) in {0, 1}.
    """
    target = mask[:, 0].long()
    weight = torch.tensor([1.0, robot_weight], dtype=logits.dtype, device=logits.device)
    loss = F.cross_entropy(logits, target, weight=weight)
    if dice_weight > 0:
        p = logits.softmax(dim=1)[:, 1]
        t = mask[:, 0].to(p.dtype)
        inter = (p * t).flatten(1).sum(1)
        dice = (2 * inter + 1) / (p.flatten(1).sum(1) + t.flatten(1).sum(1) + 1)
        loss = loss + dice_weight * (1 - dice).mean()
    if lovasz_weight > 0:
        loss = loss + lovasz_weight * lovasz_hinge(logits[:, 1] - logits[:, 0], mask[:, 0])
    return loss


class SegmenterModule(L.LightningModule):
    """Learned robot segmenter.

    Args:
        pe_bands, width, depth: the network (:class:`~selfmodel.segment.net.SegmenterNet`).
        motion_cue: feed a reference frame (the batches need ``reference``: ``data.motion_cue=true``).
        motion_input: how: "diff" (|image - reference|) or "both" (the reference frame itself).
        lr: initial Adam learning rate; decays exponentially to ``lr_final`` over the training budget:
            ``decay_steps`` (default the trainer's ``max_steps``) or the trainer's ``max_time``, whichever
            is spent first, so a time-boxed run ends at ``lr_final`` however fast the machine is.
        robot_weight: cross-entropy weight of the robot class (background has 1).
        dice_weight: weight of the soft-Dice term (0: plain cross-entropy, as in the paper).
        lovasz_weight: weight of the Lovász hinge of the robot class (0: off), a surrogate of 1 - IoU.
        input_norm: per-image input normalisation inside the network ("none", "image", "channel":
            :func:`~selfmodel.segment.net.normalise_input`), stored with the checkpoint.
        recording_cue: feed each frame's background plate from its recording (the batches need ``plate`` and
            ``plate_support``: ``data.recording_cue=true``) and, in a ``prior_share`` of the training samples,
            a prior silhouette (:func:`~selfmodel.segment.prior.perturbed_prior` of the frame's body mask).
        prior_share: share of training samples given a prior (the rest: none); validation gives none.
    """

    def __init__(
        self,
        pe_bands: int = 4,
        motion_cue: bool = False,
        motion_input: str = "diff",
        width: int = 12,
        depth: int = 3,
        lr: float = 3e-3,
        lr_final: float = 3e-4,
        decay_steps: int | None = None,
        robot_weight: float = 1.0,
        dice_weight: float = 1.0,
        weight_decay: float = 0.0,
        input_norm: str = "none",
        lovasz_weight: float = 0.0,
        recording_cue: bool = False,
        prior_share: float = 0.5,
    ) -> None:
        super().__init__()
        if lr <= 0 or lr_final <= 0:
            raise ValueError(f"model.lr and model.lr_final must be > 0, got {lr} and {lr_final}")
        if robot_weight <= 0 or dice_weight < 0 or lovasz_weight < 0:
            raise ValueError(
                f"robot_weight must be > 0, dice_weight and lovasz_weight >= 0, got {robot_weight}, "
                f"{dice_weight}, {lovasz_weight}"
            )
        if motion_input not in ("diff", "both"):
            raise ValueError(f"model.module.motion_input must be 'diff' or 'both', got {motion_input!r}")
        if decay_steps is not None and decay_steps < 1:
            raise ValueError(f"decay_steps must be >= 1 or null, got {decay_steps}")
        if recording_cue and motion_cue:
            raise ValueError("model.module.recording_cue and model.module.motion_cue cannot both be on")
        if not 0.0 <= float(prior_share) <= 1.0:
            raise ValueError(f"model.module.prior_share must be in [0, 1], got {prior_share!r}")
        self.save_hyperparameters()
        self.net = SegmenterNet(**net_kwargs(self.hparams))
        self._val_counts: list[torch.Tensor] = []  # per-frame tp, fp, fn of the validation epoch
        self._input_denoiser: torch.nn.Module | None = None
        self._denoise_fraction = 1.0

    def set_input_denoiser(self, denoiser: torch.nn.Module | None, fraction: float = 1.0) -> None:
        """Run ``denoiser`` (no gradient) on the images (and reference frames) of training and validation
        batches. Not a submodule: it is neither trained nor saved with the segmenter.

        ``fraction`` in (0, 1]: in training, each sample is denoised with this probability (drawn per sample,
        the same for its image and reference), so the network learns both on the raw corrupted inputs and on
        the denoiser's outputs (what the pipeline feeds it) at a fraction of the denoiser's cost. Validation
        batches are always denoised in full, as the pipeline does.
        """
        if not 0.0 < float(fraction) <= 1.0:
            raise ValueError(f"the input-denoiser fraction must be in (0, 1], got {fraction}")
        object.__setattr__(self, "_input_denoiser", denoiser)
        self._denoise_fraction = float(fraction)

    def prepare_batch(self, batch: dict, fraction: float = 1.0) -> dict:
        """The batch as the network trains on it: images (and references) after the input denoiser, for a
        random ``fraction`` of the samples (1: all of them)."""
        den = self._input_denoiser
        if den is None or not isinstance(batch, dict):
            return batch
        batch = dict(batch)
        n = batch["image"].shape[0] if "image" in batch else 0
        if fraction >= 1.0 or n == 0:
            pick = None
        else:
            # seeded by the step, not the global RNG: the same samples are picked after a resume
            g = torch.Generator().manual_seed(int(self.global_step))
            pick = torch.nonzero(torch.rand(n, generator=g) < fraction).flatten()
            if pick.numel() == 0:
                return batch
        with torch.no_grad():
            for key in ("image", "reference"):
                if key not in batch:
                    continue
                x = batch[key]
                if pick is None:
                    batch[key] = den(x).clamp(0.0, 1.0)
                else:
                    x = x.clone()
                    x[pick] = den(x[pick]).clamp(0.0, 1.0).to(x.dtype)
                    batch[key] = x
        return batch

    @property
    def uses_reference(self) -> bool:
        return self.net.motion in ("diff", "both")  # a reference frame (the recording cue makes its own plate)

    def logits(self, image: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 2, H, W) logits."""
        return self.net(image, reference)

    def forward(self, image: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 1, H, W) mask in {0, 1} for image (B, 3, H, W) in [0, 1]."""
        return logits_to_mask(self.net(image, reference))

    def _reference(self, batch: dict) -> torch.Tensor | None:
        if self.hparams.get("recording_cue", False):
            if "plate" not in batch:
                raise ValueError("model.module.recording_cue is set but the batches have no 'plate': set "
                                 "data.recording_cue=true")
            return torch.cat([batch["plate"], batch["plate_support"]], dim=1)
        if not self.uses_reference:
            return None
        if "reference" not in batch:
            raise ValueError(
                "model.motion_cue is set but the batches have no 'reference': set data.motion_cue=true"
            )
        return batch["reference"]

    def _loss(self, logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        hp = self.hparams
        return segmentation_loss(logits, mask, hp.robot_weight, hp.dice_weight, hp.get("lovasz_weight", 0.0))

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        batch = self.prepare_batch(batch, self._denoise_fraction)
        logits = self.net(batch["image"], self._reference(batch), self._training_prior(batch))
        loss = self._loss(logits, batch["mask"])
        self.log("train/loss", loss, prog_bar=True, batch_size=batch["image"].shape[0])
        return loss

    def _training_prior(self, batch: dict) -> torch.Tensor | None:
        """With the recording cue: a perturbed body silhouette for a ``prior_share`` of the samples (zeros and
        "no prior" for the others), drawn from the step (the same after a resume); else None."""
        share = float(self.hparams.get("prior_share", 0.5))
        if not self.hparams.get("recording_cue", False) or share <= 0:
            return None
        body = batch.get("body", batch["mask"])
        g = torch.Generator().manual_seed(int(self.global_step) * 7919 + 17)
        prior = perturbed_prior(body, g)
        given = (torch.rand(len(body), generator=g) < share).to(prior.dtype)[:, None, None, None]
        # the network reads "no prior" from its flag channel: a frame without one gets zeros and the flag 0
        return torch.cat([prior * given, given.expand_as(prior)], dim=1)

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        batch = self.prepare_batch(batch)
        logits = self.net(batch["image"], self._reference(batch))
        loss = self._loss(logits, batch["mask"])
        pred = logits_to_mask(logits)
        self._val_counts.append(confusion_counts(pred.reshape(len(pred), -1), batch["mask"].reshape(len(pred), -1)))
        self.log("val/loss", loss, batch_size=batch["image"].shape[0])

    def on_validation_epoch_start(self) -> None:
        self._val_counts = []

    def on_validation_epoch_end(self) -> None:
        if not self._val_counts:
            return
        iou, f1 = iou_f1(torch.cat(self._val_counts))
        self.log("val/iou", iou, prog_bar=True)
        self.log("val/f1", f1)

    def configure_optimizers(self):
        hp = self.hparams
        return adam_with_budget_decay(self.parameters(), hp.lr, hp.lr_final, self.training_progress, hp.weight_decay)

    def _decay_steps(self) -> int | None:
        if self.hparams.decay_steps is not None:
            return int(self.hparams.decay_steps)
        max_steps = getattr(self._trainer, "max_steps", -1) if self._trainer is not None else -1
        return int(max_steps) if max_steps and max_steps > 0 else None

    def training_progress(self, step: int) -> float:
        """Share of the training budget spent, in [0, 1]: ``step`` against the decay steps or, when the
        trainer has a time limit, its training time against that limit, whichever is further (0 with
        neither: a constant learning rate); see :func:`selfmodel.training.schedule.budget_progress`."""
        return budget_progress(self._trainer, step, self._decay_steps())

    def net_config(self) -> dict:
        """The hyperparameters that define :attr:`net` (see :func:`net_kwargs`)."""
        optional = {k: self.hparams.get(k, v) for k, v in OPTIONAL_NET_KEYS.items()}
        return {k: self.hparams[k] for k in NET_KEYS} | optional
