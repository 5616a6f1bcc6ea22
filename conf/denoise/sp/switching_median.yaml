# denoise=auto's salt-and-pepper filter (the default): the IFT-SVM switching median (as denoise=median_iftsvm).
_target_: selfmodel.denoise.iftsvm.switching_median.IFTSVMSwitchingMedian
weights: default
threshold: 0.5
candidate: 0.05
