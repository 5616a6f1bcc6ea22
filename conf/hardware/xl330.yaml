# The real arm: four Dynamixel XL330-M288-T on a U2D2 (see docs/real_arm.md). Another arm: any number of servos,
# one entry per servo in arm.ids, joint_names, offsets, directions, limits and rest (max_velocity and
# max_acceleration: one value for all, or one per servo), and robot=PATH (its URDF/MJCF) for the collision check.
# Shared by the hardware commands (conf/hardware/{record,calibrate,reboot,calibrate_camera,preview}.yaml);
# override any key on their command line, e.g. python -m hardware.record out=DIR frames=100 arm.port=/dev/ttyUSB1.
arm:
  port: /dev/ttyUSB0          # U2D2 serial device (Windows: COM3, macOS: /dev/tty.usbserial-XXXX)
  baudrate: 57600             # the XL330 factory default; 1000000 is faster once set in Dynamixel Wizard
  ids: [1, 2, 3, 4]           # base yaw, shoulder, elbow, wrist
  joint_names: [base_yaw, shoulder, elbow, wrist]
  offsets: [0, 0, 0, 0]       # ticks: reading at the zero pose minus 2048 (python -m hardware.calibrate)
  directions: [1, 1, 1, 1]    # -1 where the servo turns the other way than the simulator's joint
  limits:                     # radians, never commanded outside (the simulator's are ±pi/2)
    - [-1.5707963, 1.5707963]
    - [-1.5707963, 1.5707963]
    - [-1.5707963, 1.5707963]
    - [-1.5707963, 1.5707963]
  rest: [0.0, 0.0, 0.0, 0.0]  # pose taken at the end of a recording, before torque off
  model_number: 1200          # XL330-M288; null skips the check
  retries: 3                  # extra tries per failed packet
  settle_tol: 0.02            # rad (about 13 ticks)
  following_error: 0.3        # rad a joint may be from the goal on the wire; a joint stuck this far behind stops the move
  read_tolerance: 0.05        # rad two position reads of a resting joint agree within (plus its speed limit x dt)
  settle_timeout: 3.0         # s
  poll_interval: 0.01         # s
  max_velocity: 1.5           # rad/s per joint (~86 deg/s): written as Profile Velocity at connect
  max_acceleration: 6.0       # rad/s^2: written as Profile Acceleration; goals are interpolated within both
  command_period: 0.02        # s between interpolated goals on the wire (50 Hz)
robot: null                   # the arm's URDF/MJCF file (its moving joints in arm.ids order, limited to arm.limits):
                              # what --sim renders and record.validity=sim checks; null: the project's 4-DOF arm
camera:
  source: 0                   # device index, /dev/videoN, or a video file to replay
  capture_size: [640, 480]
  exposure: null              # fixed exposure in driver units (V4L2: 100 us); null keeps auto exposure
  timeout: 2.0                # s without a frame -> TimeoutError
  flush: 2                    # stale frames dropped after each move
  crop: true                  # centre square crop before resizing
  calibration: null           # camera YAML of python -m hardware.calibrate_camera (stored in the manifest)
record:
  resolution: 100             # square frame side stored on disk
  seed: 0                     # pose sequence; resuming needs the same seed
  validity: sim               # sim: skip poses the simulator says collide | none
  settle_delay: 0.1           # s to let the arm stop swinging after it reached the goal
  min_frame_interval: 0.0     # s, wall clock, between frames (pacing)
  white_wall: true            # recorded in front of a plain white wall (enables background compositing)
  allow_unsettled: false      # true: record a frame even when the joints did not settle (else: stop)
  base_in_mask: false         # true: the arm's static base is dark like its links, so the colour-threshold masks
                              # hold it (written into the manifest: the self-model then predicts its pixels directly)
sim:                          # only with --sim
  speed: 6.0                  # rad/s
  variant: intact
