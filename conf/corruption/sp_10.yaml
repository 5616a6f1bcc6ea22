# @package _global_
# Grid cell: sp at p = 0.1.
defaults:
  - override /noise: sp
noise:
  p: 0.1
corruption_name: sp_10
