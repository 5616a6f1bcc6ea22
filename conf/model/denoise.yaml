# Score the configured denoiser (denoise=...) on the test frames; nothing to train.
#   python evaluate.py model=denoise noise=sp noise.p=0.1 denoise=median
kind: denoise
