# The simulated 4-DOF arm (sim/arm.xml). Renders are cached under paths.cache_dir; backgrounds and
# corruptions are applied per sample on the fly.
_target_: selfmodel.data.sim.SimDataModule
variant: intact        # intact | short_link | bent_link | no_end_effector
resolution: 100        # square image side, pixels
n_train: 8000
n_val: 2000
n_test: 2000
seed: ${seed}
cache_dir: ${paths.cache_dir}/renders
batch_size: 32         # poses per training step
eval_batch_size: 32
num_workers: 0
val_subset: 64         # validation during training on the first 64 val poses
motion_cue: false
recording_cue: false   # add each frame's background plate from its recording (model.recording_cue)
plate_window: 24       # frames a background plate is taken from
progress: true
# true: each training epoch draws new backgrounds and corruptions; false: one fixed corrupted image per pose
# (FFKSM's and the paper's datasets), made once and kept in memory, so the pipeline's masks can be kept too
fresh_each_epoch: true
# Any robot (docs/robots.md): a URDF (.urdf) or MJCF (.xml) file instead of the project's arm.
robot: null            # path to the robot file; null: the project's 4-DOF arm (sim/arm.xml)
package_dirs: []       # folders holding ROS packages, for package://NAME/... mesh URIs
joints: null           # names of the joints that form q, in order; null: every moving joint of the file
joint_limits: null     # [[lo, hi], ...] radians per joint of q (null entries keep the file's); needed for continuous
rest: null             # value of every moving joint of the file when not in q (null: 0, clipped to its limits)
mask_base: null        # the static base in the mask (drawn black); null: true for a robot file, false for the arm
variant_link: null     # the link a damage variant alters on a robot file (null: chosen from the chain's end)
ee_body: null          # the link whose tip is the end-effector (null: ee_tip site, else the deepest link)
camera: null           # camera YAML to render from (selfmodel-camera/1, see docs/real_arm.md); null: FFKSM's camera
