# @package _global_
# This project's pipeline, the paper's method as written: the corruption detected from the image and undone by
# its filter (denoise=auto: blind Wiener for blur, the IFT-SVM switching median for salt-and-pepper, Non-Local
# Means refined by the IFT-SVM for Gaussian noise), then the learned segmenter (the shipped ones by default;
# segment.frame_ckpt_path=PATH for your own). Frames are segmented one by one with the single-frame segmenter
# (segment=learned's masks); where the data comes in recordings (data=labelled with recordings.csv,
# data=recorded, background=scene_recording) each recording is segmented as a whole by the segmenter of
# recordings, with the self-model's silhouettes at model.module.recording_rounds (docs/recordings.md). The
# filters run at their configured parameters: the project ships no tuned-parameter file
# (denoise.*.tuned_path=PATH loads one: docs/denoise.md). Beside it: ours_nlm (plain NLM on the Gaussian route)
# and ours_no_denoise (no filter).
defaults:
  - override /denoise: auto
  - override /denoise/gauss: nlm_iftsvm
  - override /segment: recording
pipeline_name: ours
