# @package _global_
# Task-aware denoising end to end: the denoiser's parameters (Wiener K and PSF scale, NLM h, median blend) are
# trained with the self-model, through a soft colour threshold, by the self-model's own loss.
#   python train.py experiment=task_aware noise=blur noise.sigma=2 denoise=wiener
model:
  module:
    train_pipeline: true
segment:
  temperature: 0.03
