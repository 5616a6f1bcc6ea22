# @package _global_
# This project's pipeline, the paper's method as written: the corruption detected from the image and undone by
# its filter (denoise=auto: blind Wiener for blur, the IFT-SVM switching median for salt-and-pepper, Non-Local
# Means refined by the IFT-SVM for Gaussian noise), then the learned segmenter (the shipped one by default;
# segment.ckpt_path=PATH for your own). The filters run at their configured parameters: the project ships no
# tuned-parameter file (denoise.*.tuned_path=PATH loads one: docs/denoise.md). Beside it: ours_nlm (plain NLM on
# the Gaussian route) and ours_no_denoise (no filter).
defaults:
  - override /denoise: auto
  - override /denoise/gauss: nlm_iftsvm
  - override /segment: learned
segment:
  ckpt_path: default
pipeline_name: ours
