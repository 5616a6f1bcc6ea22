# Additive Gaussian noise clip(I + N(0, sigma^2), 0, 255) (paper eq. 4). sigma in 0-255 units.
_target_: selfmodel.corrupt.noise.GaussianNoise
sigma: 25.0
