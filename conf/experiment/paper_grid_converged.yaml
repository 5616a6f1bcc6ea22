# @package _global_
# The study, converged: paper_grid's jobs trained until the clean white-wall cell is well below nearest
# neighbour, scored on 500 test poses in 2-D and 50 in 3-D, all seven corruption cells, the paper's method with
# and without its filters, three seeds. Run it (two jobs at a time on 2 cores, or on a SLURM cluster unchanged),
# then the report:
#   python train.py experiment=paper_grid_converged hydra.sweep.dir=multirun/converged \
#     hydra/launcher=joblib hydra.launcher.n_jobs=2
#   python train.py experiment=paper_grid_converged hydra.sweep.dir=multirun/converged \
#     hydra/launcher=slurm        # conf/hydra/launcher/slurm.yaml: submitit_slurm with the study's resources
#   python -m selfmodel.report sweep_dir=multirun/converged figures_dir=docs/figures
# Re-running the first command fills in only what is missing. docs/study.md has the budget and the timings.
defaults:
  - paper_grid
  - _self_

hydra:
  sweeper:
    params:
      # in paper_grid's order (corruption slowest), seed added last, so varying fastest: every cell a sweep cut
      # short has finished holds its three seeds
      corruption: clean,sp_10,gauss_25,blur_2,sp_05,gauss_15,blur_1
      background: white,clutter,scene_recording
      pipeline: ffksm,ffksm_denoised,ours,ours_no_denoise
      seed: 0,1,2

data:
  n_test: 500
  val_subset: 64
trainer:
  # the clean white-wall cell (ffksm, seed 0) reached 0.18x NN at 6,000 steps, its validation error 0.25x NN
  # near 1,500 steps and 0.20x at 3,000 (docs/study.md): 3,000 steps, ~5 minutes a job at one thread
  max_steps: 3000
  max_time: "00:00:45:00"  # a cap only: max_steps ends the run
  val_check_interval: 1000
model:
  evaluation:
    n_3d_poses: 50
