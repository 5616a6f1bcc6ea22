# Wiener deconvolution H*/(|H|^2 + K) of a Gaussian PSF. sigma: PSF sigma in pixels, null = blind (estimated
# per image from its edges, calibrated on simulated arm renders). k: noise-to-signal ratio (learnable, log).
_target_: selfmodel.denoise.wiener.Wiener
sigma: null
kernel_size: null
k: 0.001
reg: none            # none (paper) | laplacian (scikit-image's default)
boundary: symmetric  # symmetric (mirror, no ringing) | reflect | periodic (plain FFT)
min_sigma: 0.3
sigma_scale: 1.0     # blind mode: PSF sigma = sigma_scale x calibrated estimate (learnable)
# A file written by `python -m selfmodel.denoise.tune denoise=wiener ...`: its K (and sigma_scale or sigma)
# replace the values above. null: use the values above.
tuned_path: null
