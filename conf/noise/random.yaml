# A corruption type and level drawn per sample (training segmenters and the detector on all corruptions).
_target_: selfmodel.corrupt.noise.RandomCorruption
kinds: [none, blur, sp, gauss]
blur_sigma: [0.8, 3.0]   # pixels
sp_p: [0.02, 0.3]
gauss_sigma: [8.0, 50.0] # 0-255 units
kernel_size: null
