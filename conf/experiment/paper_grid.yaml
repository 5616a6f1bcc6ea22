# @package _global_
# The paper's study as one sweep: pipeline x background x corruption (type and level), each job a small
# FFKSM run scored against the simulator's clean ground truth. Run it, then build the report:
#   python train.py experiment=paper_grid hydra.sweep.dir=multirun/paper_grid
#   python -m selfmodel.report multirun/paper_grid
# Re-running the first command fills in only jobs that are missing or failed. Two jobs at a time, one thread
# each (a 2-core machine): add hydra/launcher=joblib hydra.launcher.n_jobs=2.
defaults:
  - override /trainer: default

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      # the first key varies slowest: every cell is done for all pipelines and backgrounds before the next,
      # reference levels first, so a sweep cut short still compares the pipelines
      corruption: clean,sp_10,gauss_25,blur_2,sp_05,gauss_15,blur_1
      background: white,clutter
      pipeline: ffksm,ffksm_denoised,ours

data:
  n_test: 300
  batch_size: 16           # 16 poses x 256 rays per step: half the default step, twice the steps
trainer:
  max_steps: 400
  max_time: "00:00:02:30"
  val_check_interval: 200
model:
  module:
    warmup_steps: 100
  evaluation:
    n_3d_poses: 10
num_threads: 1
