# @package _global_
# This project's pipeline: the corruption detected from the image and undone by its filter (denoise=auto),
# then the learned segmenter (the shipped one by default; segment.ckpt_path=PATH for your own).
defaults:
  - override /denoise: auto
  - override /segment: learned
segment:
  ckpt_path: default
pipeline_name: ours
