# Detect each image's corruption (type and level) and route it: blur -> Wiener, sp -> the filter of the group
# denoise/sp (conf/denoise/sp/: median_iftsvm, the IFT-SVM switching median, or median: denoise/sp=median),
# gauss -> NLM.
# tuned_path (top level): a file from `python -m selfmodel.denoise.tune denoise=auto noise=random`; each filter
# node also takes its own tuned_path (a file from tuning that filter alone).
defaults:
  - sp: median_iftsvm
  - _self_

_target_: selfmodel.denoise.auto.AutoDenoiser
pass_level: true
tuned_path: null
detector:
  _target_: selfmodel.denoise.detect.CorruptionDetector
  sp_threshold: 0.004
  noise_threshold: 4.0
  blur_threshold: 0.55
  texture_whiteness: 2.0
  texture_anisotropy: 2.0
  chroma_threshold: 8.0
wiener:
  _target_: selfmodel.denoise.wiener.Wiener
  sigma: null
  k: 0.001
  sigma_scale: 1.0
  tuned_path: null
nlm:
  _target_: selfmodel.denoise.nlm.NLM
  h_factor: 0.7
  sigma: null
  patch_size: 3
  # 7x7, not denoise=nlm's 13x13: chosen on the learned segmenter's masks (why and the numbers: docs/denoise.md,
  # bench/nlm_window.py). A tuned file must match the window.
  search_size: 7
  h_power: 0.3
  declip: true
  tuned_path: null
