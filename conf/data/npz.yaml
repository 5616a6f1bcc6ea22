# A data set in SelfSimRobot's (FFKSM's) format (docs/robots.md):
#   python train.py data=npz data.path=/path/to/data.npz
# images (N, H, W) in [0, 1] with the robot = 1 on 0 (the mask is the image itself), angles (N, DOF) in degrees,
# focal in pixels (camera on +x at 1 m looking at the origin), optional poses. Write one from any data set with
#   python -m selfmodel.data.export_npz out=FILE.npz data=sim ...
_target_: selfmodel.data.npz.NpzDataModule
path: ???              # the .npz file (mandatory)
resolution: null       # square image side; null: the file's
fractions: [0.78, 0.02, 0.2]   # train / val / test shares, drawn from the seed (FFKSM: 80/20 train/test)
workspace_radius: null # metres about the origin holding the robot; null: estimated from the masks
near: 0.6              # depth range of the rays, metres (FFKSM's)
far: 1.4
angle_units: degrees  # the unit of the file's angles: degrees (the format's) or radians
seed: ${seed}
batch_size: 32
eval_batch_size: 32
num_workers: 0
val_subset: 64
motion_cue: false
recording_cue: false   # add each frame's background plate from its recording (model.recording_cue)
plate_window: 24       # frames a background plate is taken from
progress: true
fresh_each_epoch: true
