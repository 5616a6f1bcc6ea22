# @package _global_
# FFKSM with the paper's manually applied denoising: the filter matched to the known corruption, then the
# colour threshold.
defaults:
  - override /denoise: matched
  - override /segment: color
pipeline_name: ffksm_denoised
