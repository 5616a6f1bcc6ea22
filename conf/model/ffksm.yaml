# The FFKSM self-model, sized for a CPU (FFKSM itself: width 128, 64 samples; see experiment=paper).
kind: ffksm
# data=labelled: a recording's frames split into train / val / test (its masks score the self-model, never train it)
labelled_fractions: [0.8, 0.1, 0.1]
module:
  _target_: selfmodel.ffksm.module.FFKSMModule
  field:
    width: 64
    num_frequencies: 10
    # octaves of the joint-angle encoding; FFKSM uses 10, whose finest wavelength (0.006 rad) is far below the
    # spacing of 8,000 training poses (measured in docs/architecture.md)
    joint_frequencies: 4
    n_joints: null           # null: the data's joint count (2 to 7)
    # auto: the virtual frame (rotate query points by a yaw and a pitch through the origin) when the robot's
    # kinematics have one, or, for data without kinematics (npz, recordings), when the joint-convention check
    # at the start finds which joints turn about which axes; else free-form on all joints. true: FFKSM's
    # layout with virtual_frame_axes (default [[0,0,1],[0,1,0]]) and virtual_frame_joints (default [0,1]).
    virtual_frame_prior: auto
    # where the joints enter: trunk (FFKSM: one per-pose bias on the trunk layer) | every_layer (per-pose biases
    # on every hidden layer) | gated (every_layer + per-pose gains). trunk learns the first link and averages
    # over joints 2 and 3 on a CPU budget (docs/architecture.md, "The self-model on a CPU").
    kinematic_injection: every_layer
    # softplus density starting near 0.05 per sample: robust against the all-black collapse that FFKSM's relu
    # density suffers on a CPU budget (docs/architecture.md).
    density_bias: -3.0
  renderer:
    num_samples: 24
    # where a ray's samples go: uniform (stratified over the workspace sphere's chord) | occupied (spread over
    # the cells the occupancy grid calls occupied, found by marching the chord in march_steps bins; needs
    # occupancy.enabled). The silhouette sums the samples, so a chord through the arm shorter than their
    # spacing is missed: even the exact body scores 0.26x NN with 24 uniform samples (bench/ffksm_sampling.py)
    sampling: uniform
    march_steps: 64
    workspace_radius: null   # null: the simulator's workspace sphere
    mode: ffksm              # ffksm (sum of alpha * visibility) | max (the largest of them) | nerf (transmittance)
    activation: softplus     # density activation: softplus | relu (FFKSM's)
    clamp: true
    # none: FFKSM's raw sum while training, which asks every robot ray for a sum of exactly 1 | straight_through:
    # the clamped value with the sum's gradient, so the body becomes solid (docs/architecture.md)
    train_clamp: straight_through
  rays_per_image: 256
  focus_fraction: 0.5
  focus_dilation: 4
  focus_region: mask       # mask: focus rays on the dilated mask | edge: on the band within focus_dilation px of its edge
  warmup_steps: 200
  warmup_crop: 0.5
  lr: 6.0e-3               # ahead of 3e-3 at every step of a 2,400-step run (with empty-space skipping)
  lr_final: 1.0e-4
  decay_steps: ${trainer.max_steps}
  collapse_patience: 50
  eval_coarse_to_fine: true
  train_pipeline: false
  # With a segmenter of recordings (segment=recording) and training frames in recordings: at these shares of the
  # budget the recordings are segmented again with the self-model's silhouettes as prior (docs/segmenter.md)
  recording_rounds: [0.4, 0.7]
  # where the data's masks hold a part that never moves (a robot file's base with data.mask_base, FFKSM's npz
  # images): pixels robot in >= this share of the first prepare_frames training masks are predicted directly, so
  # the field learns only what moves; null: never
  static_threshold: 0.95
  prepare_frames: 512
  convention_frames: 256   # frames of the joint-convention check (virtual_frame_prior=auto, data without kinematics)
  seed: ${seed}
  # Empty-space skipping (selfmodel/ffksm/occupancy.py, docs/architecture.md): an occupancy grid of the field
  # lets a render evaluate the field only at samples in cells where it may be dense (a sample's share
  # alpha * sigmoid(vis) >= threshold at a cell centre for some reference pose, dilated by `dilation` cells).
  # In training: from step `start` (null: the end of the warm-up) the grid is remade every `every` steps at the
  # `poses` most recent training poses (keep_robot_rays: also every sample of the rays whose target is robot);
  # the same error per step with 2-4x fewer field points. Scoring: one grid of the trained field at
  # `scoring.poses` test poses. enabled false: every sample.
  occupancy:
    enabled: true
    start: 50
    every: 50
    poses: 64
    resolution: 24
    threshold: 1.0e-3
    dilation: 1
    keep_robot_rays: false
    scoring:
      enabled: true
      poses: 128
      resolution: 32
      threshold: 1.0e-4
      dilation: 1
evaluation:
  n_3d_poses: 50           # test poses scored in 3-D (voxel grid + surface points)
  voxel_resolution: 48
  density_threshold: 0.5   # alpha = 1 - exp(-relu(sigma)) above this is occupied
  n_surface_points: 2000
  n_picture_poses: 8
