# python -m hardware.record out=DIR frames=N [--sim] [key=value ...]   (docs/real_arm.md, section 4)
defaults:
  - xl330
  - _self_
out: ???            # recording folder: created, or resumed when it holds a recording
frames: ???         # total frames the recording should hold
source: dynamixel   # dynamixel: the real arm | sim: the MuJoCo arm (--sim is short for source=sim)
progress: true      # progress bar on stderr
