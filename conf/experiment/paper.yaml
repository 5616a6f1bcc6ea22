# @package _global_
# FFKSM at its published size, for a GPU: width 128, 64 samples per ray, the peer's 10,000 + 2,000 poses,
# many more steps. python train.py experiment=paper
# FFKSM's exact network and training render: add model.module.field.kinematic_injection=trunk
# model.module.renderer.train_clamp=none (the CPU defaults every_layer / straight_through learn far faster).
defaults:
  - override /trainer: gpu

model:
  module:
    field:
      width: 128
    renderer:
      num_samples: 64
    rays_per_image: 1024
    lr: 1.0e-3
    lr_final: 5.0e-5
data:
  batch_size: 64
  eval_batch_size: 64
  val_subset: 256
  num_workers: 4
trainer:
  max_steps: 60000
  val_check_interval: 2000
  log_every_n_steps: 100
