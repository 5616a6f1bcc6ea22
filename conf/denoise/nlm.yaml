# Non-Local Means with h = h_factor * sigma * (25 / sigma)^h_power; sigma (0-255) null = estimated per image.
# 3x3 patches and h_power 0.3 were the best on the simulated arm at sigma 10-50 (docs/denoise.md).
# tuned_path: a file written by `python -m selfmodel.denoise.tune denoise=nlm ...` (null: the values here).
_target_: selfmodel.denoise.nlm.NLM
h_factor: 0.7
sigma: null
patch_size: 3
search_size: 13
min_sigma: 2.0
h_power: 0.3
declip: true         # undo the clipping bias of the averages (noise is clipped at 0 and 1)
tuned_path: null
