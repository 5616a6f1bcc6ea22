# @package _global_
# pipeline=ours with plain Non-Local Means (7x7 search window, denoise/gauss=nlm) on the Gaussian-noise route
# instead of the paper's IFT-SVM-refined NLM: the alternative reported beside ours.
defaults:
  - override /denoise: auto
  - override /denoise/gauss: nlm
  - override /segment: recording
pipeline_name: ours_nlm
