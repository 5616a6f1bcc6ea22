# FFKSM's baseline: a pixel is robot when all three channels are darker than the threshold.
_target_: selfmodel.segment.color.ColorThresholdSegmenter
threshold: 0.35
temperature: 0.0     # > 0: soft mask while training the denoiser end to end (model.module.train_pipeline=true)
