# `python -m selfmodel.denoise.tune`: the project's config (config.yaml) plus the command's own keys.
# Every argument is a Hydra override of this: denoise=nlm noise=gauss noise.sigma=30 steps=40 out=tuned/n.pt
defaults:
  - config
  - _self_

steps: 50          # Adam steps on the morphology loss
lr: 0.05
batch_size: 8      # frames per step
frames: 64         # training poses to fit on (data.n_train)
test_frames: 64    # held-out test poses scored before and after (data.n_test)
out: null          # the tuned file; null: tuned/<denoise>-<noise>.pt

data:
  n_train: ${frames}
  n_test: ${test_frames}
  n_val: 1
  progress: false
