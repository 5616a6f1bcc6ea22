# denoise=auto's Gaussian-noise filter (the default): denoise=nlm's Non-Local Means with a 7x7 search window, not
# denoise=nlm's 13x13: chosen on the learned segmenter's masks (why and the numbers: docs/denoise.md,
# bench/nlm_window.py). A tuned file (denoise.gauss.tuned_path) must match the window.
defaults:
  - /denoise/nlm@_here_
  - _self_

search_size: 7
