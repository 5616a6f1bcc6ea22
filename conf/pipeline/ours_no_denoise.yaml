# @package _global_
# pipeline=ours without its filters: the learned segmenter on the corrupted image (the paper's "noise alone" for
# its own method).
defaults:
  - override /denoise: none
  - override /segment: recording
pipeline_name: ours_no_denoise
