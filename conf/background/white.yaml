# FFKSM's setting: the robot in front of a plain white wall.
_target_: selfmodel.background.composited.WhiteBackground
value: 1.0
