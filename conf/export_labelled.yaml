# python -m selfmodel.data.export_labelled out=DIR [families=[dark,motion]] [per_family=20] [key=value ...]
# A held-out scene test set written as a labelled folder (docs/scenes.md).
out: null                 # the folder to write (must not exist or be empty)
families: null            # scene families (conf/background/scene.yaml lists them); null: the eight hard ones
per_family: 50            # frames of each family
seed: 0                   # the poses
seed_offset: 1000         # the scene stream (training draws 0): scenes training never saw
resolution: 100           # side of the written frames, pixels
textures: photos          # photos (scikit-image's: never used in training) | procedural | dir
texture_dir: null         # a folder of photographs for textures=dir
width: 640                # the sensor, pixels (its centred square is rendered, then area-downsampled)
height: 480
workers: 2                # rendering processes
texture_size: 256         # side of each wall's texture, pixels
textures_per_family: 8    # procedural textures per clutter family
recording_frames: 0       # > 0: each family's frames as recordings of this many frames (recordings.csv)
# Settings of background.scene / background.sensor (conf/background/scene.yaml) for every family, added with a
# plus: +sensor.enabled=[] (no camera model), +scene.clutter_front=[0,0]; a family's own settings win, except
# parts switched off ([0,0] counts, arm_colours=[], sensor.enabled); unknown keys fail naming the allowed ones.
scene: {}
sensor: {}
