# denoise=auto's salt-and-pepper filter with denoise/sp=median: the plain 3x3 median (as denoise=median).
_target_: selfmodel.denoise.median.Median
kernel_size: 3
tuned_path: null
