# @package _global_
# The paper's study as one sweep: pipeline x background x corruption (type and level), each job a small
# FFKSM run scored against the simulator's clean ground truth. Run it, then build the report:
#   python train.py experiment=paper_grid hydra.sweep.dir=multirun/paper_grid
#   python -m selfmodel.report multirun/paper_grid
# Re-running the first command fills in only jobs that are missing or failed. Parallel jobs on one machine:
# add hydra/launcher=joblib hydra.launcher.n_jobs=2 (each job then gets fewer cores).
defaults:
  - override /trainer: default

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      pipeline: ffksm,ffksm_denoised,ours
      background: white,clutter
      corruption: clean,blur_1,blur_2,sp_05,sp_10,gauss_15,gauss_25

data:
  n_test: 500
trainer:
  max_steps: 600
  max_time: "00:00:01:30"
  val_check_interval: 300
model:
  evaluation:
    n_3d_poses: 10
num_threads: 2
