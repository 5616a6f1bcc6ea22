# A labelled image folder (held-out or hand-labelled frames; docs/scenes.md):
#   python evaluate.py model=segmenter ckpt_path=PATH data=labelled data.path=DIR
# DIR/frames/NNNNNN.png (RGB), DIR/masks/NNNNNN.png (255 = arm, 0 = not), DIR/joints.csv (index,q0..qN),
# optional DIR/families.csv (index,family): scored per family; optional DIR/recordings.csv (index,recording).
# fractions null: every frame is in the test split (a held-out set); [train, val, test]: a recording that trains
# a self-model (model=ffksm sets [0.8, 0.1, 0.1]; the folder's masks only score it).
_target_: selfmodel.data.labelled.LabelledDataModule
path: ???              # the folder (mandatory)
robot: null            # the robot file the folder shows (sim/arm.xml: the project's arm): its 3-D body and
                       # end-effector score the self-model (voxel IoU, end-effector error); never trained on
resolution: 100        # frames are centre-cropped to a square and area-resized to this
seed: ${seed}
batch_size: 32
eval_batch_size: 32
num_workers: 0
motion_cue: false
recording_cue: false   # add each frame's background plate from its recording (model.recording_cue)
plate_window: 24       # frames a background plate is taken from
progress: true
# false: the frames are scored as they are (background= is never applied to them); true: the configured noise=
# corrupts them first (model=segmenter's default is noise=random)
apply_noise: false
fractions: ${oc.select:model.labelled_fractions,null}
fresh_each_epoch: true
