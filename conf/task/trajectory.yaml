# @package _global_
# python -m selfmodel.tasks task=trajectory ckpt_path=PATH [key=value ...]  (see docs/tasks.md)
# (the package line puts these keys at the top level of conf/task_command.yaml)
spiral:
  centre: [0.05, 0.0, 0.17]   # metres; the helix must stay within the arm's reach (0.26 m from the shoulder)
  radius: 0.05
  pitch: 0.03                 # advance along the axis per turn, metres
  turns: 2.0
  n_waypoints: 24
  axis: x                     # x points at the camera: circles in the image plane
restarts: 4                   # random poses the first waypoint is solved from
rest_weight: 1.0e-5           # m^2 per rad^2: resolves the arm's redundancy towards the straight pose
steps: 40                     # farthest: gradient steps per waypoint (warm-started from the previous one)
first_steps: 100              # farthest: steps at the first waypoint
lr: 0.1                       # farthest: Adam on the joint angles, radians; decays tenfold over each waypoint
estimate:
  # chain: the tip of the chain and the joints' axes found from the field, inverse kinematics through them
  # (selfmodel/tasks/chain_ik.py); farthest: the soft farthest occupied point, gradient descent through the
  # field (selfmodel.tasks.trajectory.SoftEndEffector)
  method: chain
  threshold: 0.5              # occupancy threshold on alpha, as in model.evaluation.density_threshold
  resolution: 48              # chain: grid cells across the workspace
  relinearize: 4              # chain: times per waypoint the tip and axes are found again at the new pose
  retry_tolerance: 0.005      # chain: metres; a waypoint the self-model believes missed by more is also solved
                              # from `restarts` random poses (null: warm starts only)
  spacing: 0.015              # farthest: query grid, metres (cost goes as spacing^-2)
  slab: 0.025                 # farthest: |y| half-thickness of the query set in the frame of joints 0 and 1
  r_min: 0.05                 # farthest
  beta: 200.0                 # farthest: 1/m, soft argmax on distance from the shoulder
  softness: 0.4               # farthest: the gate opens from threshold - softness to threshold + softness
floor_restarts: 8             # the simulator's own IK (the floor), random restarts where warm starts fail
seed: 0
