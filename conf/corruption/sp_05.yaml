# @package _global_
# Grid cell: sp at p = 0.05.
defaults:
  - override /noise: sp
noise:
  p: 0.05
corruption_name: sp_05
