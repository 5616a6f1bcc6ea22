# @package _global_
# Grid cell: blur at sigma = 2.0.
defaults:
  - override /noise: blur
noise:
  sigma: 2.0
corruption_name: blur_2
