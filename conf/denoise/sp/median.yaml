# denoise=auto's salt-and-pepper filter with denoise/sp=median: denoise=median's plain 3x3 median.
defaults:
  - /denoise/median@_here_
