# @package _global_
# Grid cell: sp at p = 0.2.
defaults:
  - override /noise: sp
noise:
  p: 0.2
corruption_name: sp_20
