# @package _global_
# Grid cell: blur at sigma = 3.0.
defaults:
  - override /noise: blur
noise:
  sigma: 3.0
corruption_name: blur_3
