# k x k median, reflect border; blend a: output (1 - a) x + a median(x), 1 = plain median (learnable).
_target_: selfmodel.denoise.median.Median
kernel_size: 3
blend: 1.0
learn_blend: true
# A file written by `python -m selfmodel.denoise.tune denoise=median ...` (its blend replaces the one above).
tuned_path: null
