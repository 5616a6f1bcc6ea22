# Non-Local Means with h = h_factor * sigma; sigma (0-255) null = estimated per image.
_target_: selfmodel.denoise.NLM
h_factor: 0.7
sigma: null
patch_size: 5
search_size: 13
min_sigma: 2.0
