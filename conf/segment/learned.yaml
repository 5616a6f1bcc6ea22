# The learned segmenter, loaded from a checkpoint written by `python train.py model=segmenter`.
_target_: selfmodel.segment.learned.LearnedSegmenter
ckpt_path: default   # "default": the shipped segmenter; or a checkpoint from train.py model=segmenter
