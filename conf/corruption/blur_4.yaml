# @package _global_
# Grid cell: blur at sigma = 4.0.
defaults:
  - override /noise: blur
noise:
  sigma: 4.0
corruption_name: blur_4
