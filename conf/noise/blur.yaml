# Gaussian blur I * G_sigma (paper eq. 1). sigma in pixels; kernel_size odd, null = 2*ceil(3*sigma)+1.
_target_: selfmodel.corrupt.noise.GaussianBlur
sigma: 1.5
kernel_size: null
