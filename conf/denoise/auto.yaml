# Detect each image's corruption (type and level) and route it: blur -> Wiener, sp -> the filter of the group
# denoise/sp (conf/denoise/sp/: median_iftsvm, the IFT-SVM switching median, or median: denoise/sp=median),
# gauss -> the filter of the group denoise/gauss (conf/denoise/gauss/: nlm, Non-Local Means with a 7x7 search
# window, or nlm_iftsvm, NLM refined by the IFT-SVM: denoise/gauss=nlm_iftsvm, what pipeline=ours runs).
# tuned_path (top level): a file from `python -m selfmodel.denoise.tune denoise=auto noise=random`; each filter
# node also takes its own tuned_path (a file from tuning that filter alone).
defaults:
  - sp: median_iftsvm
  - gauss: nlm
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
