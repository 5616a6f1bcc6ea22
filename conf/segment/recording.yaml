# The segmenter of recordings: each recording segmented as a whole, in passes against its background plate
# (selfmodel/segment/recording.py), with the self-model's silhouettes as prior in the self-model's loop
# (model.module.recording_rounds). Frames without a recording go to the single-frame segmenter (frame_ckpt_path).
_target_: selfmodel.segment.recording.recording_segmenter
ckpt_path: default   # "default": the shipped one (python train.py model=segmenter_recording); or your checkpoint
frame_ckpt_path: default  # frames without a recording: this single-frame segmenter (default: segment=learned's
                          # shipped one, the same masks); null: the recording network with an empty plate
                          # (then frame_share=0)
passes: 1            # segmentation passes; each pass's masks clean the next pass's plate (2: docs/recordings.md)
window: 24           # frames a background plate is taken from
stride: 4            # frames in a row that share one plate
exclusion_px: 3      # a pass's masks, dilated by this, are left out of the next pass's plate
adapt_steps: 0       # > 0: a copy of the network fine-tuned this many steps on the recording's confident pixels
                     # segments it once more (selfmodel/segment/adapt.py; measured in docs/recordings.md)
adapt_low: 0.1       # a first-pass probability of arm at or below this is a background label
adapt_high: 0.9      # at or above this, an arm label
adapt_lr: 3.0e-4     # Adam's learning rate of the fine-tuning
frame_share: 0.4     # share of the single-frame segmenter's (frame_ckpt_path) probability of arm blended into
                     # every pass of a recording (docs/recordings.md); 0: the recording network alone
