# scikit-image's bundled real photographs (astronaut, coffee, chelsea, ...): a held-out TEST background that
# needs no folder. Never train on it.
_target_: selfmodel.background.composited.SamplePhotoBackground
min_crop: 0.35
flip: true
