# Switching median for salt-and-pepper noise: an intuitionistic fuzzy twin SVM flags impulses, and only those
# are replaced, by the median of the unflagged pixels of the smallest 3x3 / 5x5 / 7x7 window that has any.
# weights: "default" = the shipped selfmodel/denoise/weights/median_iftsvm.pt, or a path to a refitted file.
# threshold: detector probability above which a pixel is not a median source; candidate: above which it may
# be replaced at all.
_target_: selfmodel.denoise.iftsvm.switching_median.IFTSVMSwitchingMedian
weights: default
threshold: 0.5
candidate: 0.05
