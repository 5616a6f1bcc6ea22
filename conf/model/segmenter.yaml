# @package _global_
# The learned segmenter: RGB + positional encoding (+ motion cue) -> robot mask.
# `python train.py model=segmenter` trains it on the simulated arm over every clutter family and every
# corruption at random levels; the checkpoint then serves `segment=learned segment.ckpt_path=PATH`.
# Global package, because it also sets what the model trains on (clutter, random corruptions, motion cue).
# Held-out testing: `python evaluate.py model=segmenter ckpt_path=PATH background=images background.dir=DIR`.
# The shipped model (selfmodel/segment/weights/segmenter.ckpt) is these defaults trained on a mix of
# 3-D scenes and composites: `python train.py model=segmenter background=scene background.composite_share=0.75
# background.composite_fresh=true data.n_train=8000 data.n_val=100 data.n_test=100` (docs/segmenter.md).
defaults:
  - /denoise@model.evaluation.denoise: auto   # the grid's denoiser (the issue's conditions: denoise=auto)
  - override /background: clutter
  - override /noise: random

num_threads: 1             # the network on one core; the data worker (data.num_workers) on the other
data:
  motion_cue: ${model.motion_cue}
  recording_cue: ${model.recording_cue}
  batch_size: 16
  num_workers: 1           # backgrounds and corruptions made on a second core while the network trains on one
trainer:
  max_steps: 20000
  max_time: "00:00:29:00"   # + ~10 s of set-up: from scratch in under 30 minutes (num_threads=1 + the worker)
  val_check_interval: 1000
model:
  kind: segmenter
  motion_cue: false        # also feed a frame of the same scene with the arm elsewhere (data.reference)
  recording_cue: false     # also feed each frame's background plate from its recording and a prior silhouette
                           # (model=segmenter_recording; docs/segmenter.md)
  scene_camera: per_frame  # background=scene: a camera jittered per frame (background.camera_jitter), so the
                           # network learns no one camera's pose prior (the self-model's scenes: none)
  train_denoise: false     # share of training samples fed after model.evaluation.denoise (the pipeline's
                           # denoise=auto), the rest raw: false/0 none, true/1 all, or a fraction
                           # (measured in docs/segmenter.md)
  module:
    _target_: selfmodel.segment.module.SegmenterModule
    pe_bands: 4            # L frequency bands of gamma(x, y); 0 turns the positional encoding off
    motion_cue: ${model.motion_cue}
    motion_input: diff     # diff: |image - reference| | both: the reference frame itself
    recording_cue: ${model.recording_cue}
    prior_share: 0.5       # with the recording cue: share of training frames given a perturbed prior silhouette
    width: 12              # channels at full resolution (x2 per level); 8 saturates (docs/segmenter.md)
    depth: 3               # 2x downsamplings
    input_norm: none       # per-image input normalisation in the network: none | image (mean/std of the frame)
                           # | channel (per colour channel: also white balance); stored with the checkpoint
    lr: 3.0e-3             # decays exponentially to lr_final over decay_steps or trainer.max_time,
    lr_final: 3.0e-4       # whichever is spent first (a time-boxed run ends at lr_final)
    decay_steps: ${trainer.max_steps}
    robot_weight: 1.0      # cross-entropy weight of the robot class
    dice_weight: 1.0       # + soft Dice on the robot class (0: plain cross-entropy, as in the paper)
    lovasz_weight: 0.0     # + Lovasz hinge of the robot class (a surrogate of 1 - IoU; 0: off)
    weight_decay: 0.0
  evaluation:              # the grid's denoiser: model.evaluation.denoise (auto, from the defaults list;
                           # `denoise@model.evaluation.denoise=none` scores the raw corrupted inputs)
    max_batches: null      # limit the configured test split (null: all of it; a folder's families: their frames
                           # among those scored)
    heldout_grid: false    # also score the held-out grid below (about a minute); true: the Table-I-like table
    fold_batchnorm: true   # score the network in inference form (BatchNorm folded into the convolutions, the
                           # positional encoding's term once): the same masks up to float rounding, ~1.5x
                           # faster (docs/segmenter.md, "Scoring speed"); false: the trained module as it is
    net_batch: 16          # frames per network call when scoring (null: the loader's batch); 8-16 fastest at
                           # 1 thread, 16-32 at 2 (docs/segmenter.md, "Scoring speed")
    num_threads: all       # torch threads of the network while scoring: all (every CPU this process may use),
                           # an integer, or null (the run's num_threads, 1 above, set for training). On a machine
                           # busy with other jobs 2 threads were 3x slower than 1: set 1 there. The scores are
                           # bit-identical at 1 and 2 (docs/segmenter.md, "Scoring speed")
    n_poses: 100           # test poses per grid condition
    grid:                  # held-out conditions (backgrounds never used in training) x corruptions
      backgrounds:
        photos:
          _target_: selfmodel.background.composited.SamplePhotoBackground
        clutter_unseen:
          _target_: selfmodel.background.composited.ProceduralBackground
          families: mixed
          seed_offset: 1
      corruptions:
        clean: null
        blur:
          _target_: selfmodel.corrupt.noise.GaussianBlur
          sigma: 1.5
        sp:
          _target_: selfmodel.corrupt.noise.SaltAndPepper
          p: 0.1
        gauss:
          _target_: selfmodel.corrupt.noise.GaussianNoise
          sigma: 25.0
