# @package _global_
# The paper's study as one quick sweep: pipeline x background x corruption (the four reference cells), each job a
# small FFKSM run scored under both protocols (the simulator's clean truth; the masks its own pipeline makes of
# the corrupted test images). One seed; the report shows intervals over its test poses. Run it, then the report:
#   python train.py experiment=paper_grid hydra.sweep.dir=multirun/paper_grid \
#     hydra/launcher=joblib hydra.launcher.n_jobs=2
#   python -m selfmodel.report sweep_dir=multirun/paper_grid
# Re-running the first command fills in only jobs that are missing or failed; seed=1 in the same folder adds a
# seed. The other three cells of the converged grid: corruption=sp_05,gauss_15,blur_1. On a 2-core machine: two
# jobs at a time, one thread each (docs/study.md has the timings). experiment=paper_grid_converged is the
# study's converged, three-seed version.
defaults:
  - override /trainer: default

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      # the first key varies slowest: every cell is done for all pipelines and backgrounds before the next,
      # the clean and strongest reference levels first, so a sweep cut short still compares the pipelines
      corruption: clean,sp_10,gauss_25,blur_2
      background: white,clutter,scene_recording
      pipeline: ffksm,ffksm_denoised,ours

data:
  # The grid's data stream: every pose, background, scene and corruption of a job is drawn from data.seed =
  # seed + 1000, streams the shipped segmenter (trained at data.seed 0) never saw, while seed seeds the model
  # (tests/test_study_streams.py proves the streams disjoint). Jobs of one seed share their test poses, so the
  # report pairs their errors pose by pose.
  seed: ${add:${seed},1000}
  n_train: 2000            # each pose corrupted once (fresh_each_epoch: false), as the paper's image set
  n_test: 100
  val_subset: 16
  batch_size: 16           # 16 poses x 256 rays per step
  fresh_each_epoch: false  # the pipeline segments each training image once; its masks are kept
  progress: false
trainer:
  max_steps: 300           # the whole quick grid within 30 minutes on 2 cores (docs/study.md)
  max_time: "00:00:08:00"  # a cap only: max_steps ends the run (a step ~0.2 s at one thread; ours in a scene
                           # recording also re-segments its 2,000 frames twice, ~100 s each)
  val_check_interval: 150
  enable_progress_bar: false  # parallel jobs write logs, not terminals
model:
  module:
    lr: 3.0e-3             # the rate the grid's cells in docs/study.md were measured with
    warmup_steps: 100
    decay_steps: ${trainer.max_steps}
  evaluation:
    n_3d_poses: 10
    n_picture_poses: 4     # the test frames kept for the report's mask grids (test_examples.npz)
num_threads: 1

# Downstream tasks in the reference salt-and-pepper cell, every background, every pipeline, at small budgets.
tasks:
  run: [trajectory, damage]
  corruptions: [sp_10]
  trajectory:
    spiral: {n_waypoints: 12}
    steps: 20
    first_steps: 50
    restarts: 2
    floor_restarts: 4
  damage:
    detect: {n_calibration: 32, n_intact: 16, n_damaged: 16, metric: iou}  # a shorter link lowers the MSE
    recover: {frames: [10, 100, 1000], max_steps: 60, batch_size: 16}
    n_test: 32
