# FFKSM's baseline: a pixel is robot when all three channels are darker than the threshold.
_target_: selfmodel.segment.color.ColorThresholdSegmenter
threshold: 0.35
