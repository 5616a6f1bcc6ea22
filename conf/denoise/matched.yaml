# The filter for the corruption this run applies, at its known level (the paper's "manually applied" denoising):
# blur -> Wiener with the true PSF, sp -> 3x3 median, gauss -> NLM with the true sigma, none -> nothing.
_target_: selfmodel.denoise.matched.MatchedDenoiser
noise: ${noise}
median_size: 3
