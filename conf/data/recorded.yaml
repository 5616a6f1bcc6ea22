# A recording of the arm made with `python -m hardware.record` (see docs/real_arm.md):
#   python train.py data=recorded data.path=/path/to/recording
# `mask` comes from FFKSM's colour threshold on the clean frame (no simulator ground truth), `ee` is NaN,
# `q` is the measured joint angle. Backgrounds can be composited only for recordings on a white wall.
_target_: selfmodel.data.recorded.RecordedDataModule
path: ???              # the recording folder (mandatory)
resolution: 100        # square image side, pixels (recorded frames are resized when they differ)
n_train: 8000          # 8,000 + 2,000 = the paper's 10,000 training images
n_val: 2000
n_test: 2000           # scaled down proportionally when the recording holds fewer frames
fractions: null        # or [train, val, test] shares of the recording, e.g. [0.7, 0.15, 0.15]
seed: ${seed}
batch_size: 32
eval_batch_size: 32
num_workers: 0
val_subset: 64
motion_cue: false
recording_cue: false   # add each frame's background plate from its recording (model.recording_cue)
plate_window: 24       # frames a background plate is taken from
progress: true
# true: each training epoch draws new backgrounds and corruptions; false: one fixed corrupted image per pose
# (FFKSM's and the paper's datasets), made once and kept in memory, so the pipeline's masks can be kept too
fresh_each_epoch: true
mask_threshold: 0.35   # robot = every channel below this (segment=color's default)
camera: null           # camera YAML (selfmodel-camera/1, hardware.calibrate_camera); null: FFKSM's camera
workspace_radius: null # metres; null: the simulated arm's (sim.arm.WORKSPACE_RADIUS)
