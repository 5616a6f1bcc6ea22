# python -m selfmodel.tasks.score_recordings data.path=DIR [key=value ...]   (docs/recordings.md)
# A folder of recordings (a labelled folder with recordings.csv) segmented recording by recording; long ones with
# a self-model fitted to them (model=ffksm) whose silhouettes segment them again.
defaults:
  - model: ffksm
  - noise: none
  - denoise: none
  - segment: recording
  - _self_

seed: 0
num_threads: null        # torch threads (null: torch's default)
out_dir: null            # where the tables go (null: outputs/score_recordings/<the folder's name>)
data:
  path: ???              # the folder (frames/, masks/, joints.csv, recordings.csv; optional families.csv)
  resolution: 100
  batch_size: 32         # poses per self-model training step
trainer:
  max_steps: 100000      # the self-model's budget is loop.minutes; its learning rate decays over that time
loop:
  min_frames: 500        # recordings with at least this many frames get the self-model loop
  minutes: 8             # self-model training per recording
