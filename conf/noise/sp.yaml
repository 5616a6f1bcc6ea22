# Salt-and-pepper (paper eq. 3): each pixel 0 w.p. p/2, 1 (255) w.p. p/2. p in [0, 1].
_target_: selfmodel.corrupt.noise.SaltAndPepper
p: 0.1
