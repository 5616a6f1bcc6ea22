# @package _global_
# The prior system: FFKSM's colour threshold on the corrupted image, no denoising.
defaults:
  - override /denoise: none
  - override /segment: color
pipeline_name: ffksm
