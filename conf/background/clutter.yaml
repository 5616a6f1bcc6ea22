# Procedural clutter, one family drawn per sample.
# families: mixed (all) | foliage | blobs | dark | lab | stripes | fractal | a list, e.g. [foliage, lab]
# seed_offset separates streams: train with 0, evaluate held-out scenes with another value.
_target_: selfmodel.background.composited.ProceduralBackground
families: mixed
seed_offset: 0
blur_prob: 0.3
