# @package _global_
# Grid cell: gauss at sigma = 75.0.
defaults:
  - override /noise: gauss
noise:
  sigma: 75.0
corruption_name: gauss_75
