# @package _global_
# Task-aware denoising in the study: paper_grid's budget, the denoised-FFKSM pipeline with its filter's parameters
# trained end to end by the self-model's loss (through a soft colour threshold), in the reference cells on the
# white wall. Put it in the same folder as the paper_grid sweep and the report sets the two side by side
# (its `experiment` column tells them apart):
#   python train.py experiment=paper_grid_task_aware hydra.sweep.dir=multirun/paper_grid/task_aware \
#     hydra/launcher=joblib hydra.launcher.n_jobs=2
defaults:
  - paper_grid
  - _self_

hydra:
  sweeper:
    params:
      corruption: blur_2,sp_10,gauss_25
      background: white
      pipeline: ffksm_denoised

trainer:
  max_time: "00:00:12:00"  # gradients through the filters (NLM above all) make a step several times slower
model:
  module:
    train_pipeline: true
segment:
  temperature: 0.03
tasks:
  run: []
