# @package _global_
# Grid cell: gauss at sigma = 25.0.
defaults:
  - override /noise: gauss
noise:
  sigma: 25.0
corruption_name: gauss_25
