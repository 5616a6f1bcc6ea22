# python -m hardware.calibrate [key=value ...]: measure arm.offsets at the zero pose (torque off)
defaults:
  - xl330
  - _self_
samples: 5          # position reads averaged
