# @package _global_
# Grid cell: no corruption.
defaults:
  - override /noise: none
corruption_name: clean
