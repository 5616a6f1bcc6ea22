# denoise=auto's Gaussian-noise filter with denoise/gauss=nlm_iftsvm (the paper's, picked by pipeline=ours):
# denoise=nlm_iftsvm's Non-Local Means at two strengths blended per pixel by the IFT-SVM; it takes the detector's
# sigma. Its NLM pair (5x5 patches, 11x11 search window) is the one its classifier was fitted with: the weights
# file fixes it.
defaults:
  - /denoise/nlm_iftsvm@_here_
