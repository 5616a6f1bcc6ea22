# Detect each image's corruption (type and level) and route it: blur -> Wiener, sp -> median, gauss -> NLM.
# To use the IFT-SVM switching median for sp, replace the median node, e.g. with that config's node.
_target_: selfmodel.denoise.detect.AutoDenoiser
pass_level: true
detector:
  _target_: selfmodel.denoise.detect.CorruptionDetector
  sp_threshold: 0.004
  noise_threshold: 4.0
  blur_threshold: 0.55
wiener:
  _target_: selfmodel.denoise.Wiener
  sigma: null
  k: 0.001
median:
  _target_: selfmodel.denoise.Median
  kernel_size: 3
nlm:
  _target_: selfmodel.denoise.NLM
  h_factor: 0.7
  sigma: null
