# python -m hardware.preview [--sim] [out=preview.png]   (docs/real_arm.md, section 6)
defaults:
  - xl330
  - _self_
out: preview.png      # the contact sheet (PNG): one row per pose
source: dynamixel     # dynamixel | sim (--sim)
preview:
  poses: 4            # the rest pose + the first poses of record.seed's sequence
  max_velocity: 0.5   # rad/s, slower than arm.max_velocity (the lower of the two is used)
  points: 3000        # silhouette surface points drawn
  mask_threshold: 0.35
  segmenter: default  # learned mask checkpoint (default: the shipped one); null: no learned mask
  sim_resolution: 200 # --sim: rendered image side, pixels
