# The arm rendered inside lit, cluttered 3-D scenes and seen through a camera model (docs/scenes.md):
#   python train.py model=segmenter background=scene
# Frames are rendered once per pose and cached like the white-wall renders; noise= still applies on top.
# Every range is [low, high] drawn uniformly per frame; a count of [0, 0] or an empty list switches a part off.
_target_: selfmodel.background.scene.SceneBackground
families: mixed          # mixed (all) | hard | random | dark | shadow | occluded | glare | low_light | motion
                         # | foliage | lab | a list, e.g. [dark, occluded]
width: 640               # the sensor in pixels; its centred height x height square is rendered, then
height: 480              # area-downsampled to data.resolution
textures: procedural     # procedural (clutter generators) | photos (scikit-image's: held-out tests only) | dir
dir: null                # a folder of PNG/JPEG photos for textures: dir
texture_size: 256        # side of each wall's texture, pixels
textures_per_family: 8   # procedural textures per clutter family
shadow_size: 512         # shadow-map side, pixels (a pass per shadow-casting light; 1024 looks the same at 100 px, docs/scenes.md)
seed_offset: 0           # another value: other scenes for the same poses (held-out sets)
coverage_tries: 8        # redraws of an occluded scene until its front objects cover 10-40 % of the arm
workers: 2               # rendering processes (1: in the main process)
# per_frame: every frame its own camera jitter (the scene.camera_* ranges: many cameras, what the segmenter
# trains on); fixed: one jittered camera drawn from the seed for every frame of every split (a bench's camera a
# few mm off its calibration); none: the configured camera in every frame (a calibrated bench: what the
# self-model renders with). Default: the model's model.scene_camera (per_frame for model=segmenter), else none.
camera_jitter: ${oc.select:model.scene_camera,none}
# Recordings (docs/scenes.md): 0, every frame its own scene; N, the frames of a split come in recordings of N
# consecutive frames, one scene, one camera and one arm look each, while the arm moves (what a real robot records)
recording_frames: 0
shared_scene: false              # true: recording k of every split in one scene (a long recording split in time)
recording_drift:                 # how a recording's camera settings drift over it
  exposure_ev: 0.3               # peak to peak, stops
  white_balance: 0.06            # peak to peak, relative red and blue gains
scene:                   # sim.scene.SceneRanges
  backdrops: [1, 3]                # textured planes behind the arm (0-3)
  backdrop_distance: [0.35, 0.9]   # m behind the arm's reach
  backdrop_tilt_deg: [0.0, 30.0]   # tilt away from facing the camera (0-80)
  backdrop_size: [0.4, 1.2]        # half-side, m
  table: true                      # a textured table under the base
  table_drop: [0.0, 0.0]           # m below the base's bottom
  clutter_behind: [2, 7]           # objects around and behind the arm (at most 12 with the front ones)
  clutter_front: [0, 2]            # objects between the camera and the arm
  clutter_size: [0.015, 0.06]      # half-size of a primitive, m
  clutter_shapes: [box, sphere, cylinder, capsule, ellipsoid, rock, bottle, ring]
  clutter_arm_coloured: 0.3        # share of objects in the arm's colour (0-1)
  front_distance: [0.35, 0.7]      # m from the camera, objects in front
  lights: [1, 3]                   # spot lights (0-3; [0, 0]: the robot file's headlight only)
  light_temperature_k: [2700.0, 7500.0]
  light_intensity: [0.35, 0.9]     # diffuse intensity (0-3)
  light_elevation_deg: [15.0, 80.0]
  light_azimuth_deg: [-150.0, 150.0]   # 0: from the camera's side
  ambient: [0.05, 0.3]             # headlight ambient while lights are on (0-1)
  shadows: true
  shadow_lights: 1                 # how many of the lights cast shadows
  arm_colours: [black, grey, white, printed, band]   # [] keeps the robot file's materials
  arm_specular: [0.0, 0.6]         # 0-1
  arm_shininess: [0.0, 0.8]        # 0-1
  arm_reflectance: [0.0, 0.15]     # 0-1; MuJoCo mirrors only on planes and boxes' top faces: on the arm it rarely shows
  camera_shift_m: 0.003            # standard deviation per axis, m
  camera_rotation_deg: 0.3         # standard deviation of the rotation, degrees
  fov_jitter_deg: 0.5              # standard deviation of the vertical field of view, degrees
sensor:                  # selfmodel.corrupt.sensor.SensorRanges, applied at the render's size before downsampling
  exposure_ev: [-1.0, 0.7]         # stops (-8..8)
  gamma: [1.8, 2.6]                # tone curve x^(1/gamma) of linear light (2.2: neutral)
  white_balance: [0.8, 1.25]       # red and blue gains
  vignetting: [0.0, 0.5]           # darkening of the sensor's corners (0-1)
  defocus_px: [0.0, 2.5]           # disc radius at the render's size
  motion: [0.0, 0.15]              # share of the move to the previous pose during the exposure (0-1)
  motion_prob: 0.5                 # share of frames with motion blur
  shot_noise: [0.0, 0.01]          # Poisson variance per unit intensity
  read_noise: [0.0, 0.0005]        # Gaussian read-noise variance
  jpeg_quality: [40, 95]           # 1-100; [0, 0]: no JPEG
  enabled: [exposure, gamma, white_balance, vignetting, defocus, motion, noise, jpeg]   # []: every effect off
# Training on a mix: this share of frames (drawn per frame) is the white-wall render pasted onto
# `composite` instead of a scene, e.g. background.composite_share=0.5 (0: scenes only).
# The shipped segmenter: composite_share=0.75 with composite_fresh=true (docs/segmenter.md).
composite_share: 0.0
composite_fresh: false    # true: a fresh composite background per sample and epoch (as background=clutter gives),
                          # pasted behind the cached white-wall arm; false: the one cached with the render
composite:
  _target_: selfmodel.background.composited.ProceduralBackground
  families: mixed
  seed_offset: 0
  blur_prob: 0.3
