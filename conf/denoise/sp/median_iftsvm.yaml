# denoise=auto's salt-and-pepper filter (the default): denoise=median_iftsvm's IFT-SVM switching median.
defaults:
  - /denoise/median_iftsvm@_here_
