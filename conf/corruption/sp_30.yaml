# @package _global_
# Grid cell: sp at p = 0.3.
defaults:
  - override /noise: sp
noise:
  p: 0.3
corruption_name: sp_30
