# @package _global_
# The segmenter of recordings: model=segmenter with the recording cue, trained on one-scene recordings of lit,
# cluttered 3-D scenes (every family, every corruption at random levels): each frame with its recording's
# background plate and, for half the frames, a perturbed prior silhouette (docs/segmenter.md).
#   python train.py model=segmenter_recording          # the shipped weights (selfmodel/segment/weights/)
# It serves segment=recording (segment.ckpt_path=PATH for your own).
defaults:
  - segmenter
  - override /background: scene

model:
  recording_cue: true
background:
  recording_frames: 60     # frames per training recording
data:
  n_train: 8000
  n_val: 120
  n_test: 240
