# @package _global_
# Grid cell: gauss at sigma = 15.0.
defaults:
  - override /noise: gauss
noise:
  sigma: 15.0
corruption_name: gauss_15
