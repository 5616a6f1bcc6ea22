# @package _global_
# Grid cell: blur at sigma = 1.0.
defaults:
  - override /noise: blur
noise:
  sigma: 1.0
corruption_name: blur_1
