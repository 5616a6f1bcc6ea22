# @package _global_
# This project's pipeline for recordings: denoise=auto as in pipeline=ours, then the segmenter of recordings (segment=recording:
# every recording segmented as a whole against its background plate, and again with the self-model's
# silhouettes at model.module.recording_rounds; docs/recordings.md). Frames without a recording are segmented
# alone.
defaults:
  - override /denoise: auto
  - override /denoise/gauss: nlm_iftsvm
  - override /segment: recording
segment:
  ckpt_path: default
pipeline_name: ours_recording
