# FFKSM's setting: the robot in front of a plain white wall.
_target_: selfmodel.data.backgrounds.WhiteBackground
value: 1.0
