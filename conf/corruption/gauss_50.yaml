# @package _global_
# Grid cell: gauss at sigma = 50.0.
defaults:
  - override /noise: gauss
noise:
  sigma: 50.0
corruption_name: gauss_50
