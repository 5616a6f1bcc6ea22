# Random crops of your own photographs: background=images background.dir=PATH (PNG/JPEG, any size).
_target_: selfmodel.background.composited.ImageFolderBackground
dir: ???
min_crop: 0.35
recursive: true
flip: true
