# python -m selfmodel.data.export_npz out=FILE.npz [data=sim|recorded|npz] [data.key=value ...]  (docs/robots.md)
# train.py's config, so every override that selects data applies (data=..., data.*, seed).
defaults:
  - config
  - _self_

out: null   # the .npz file to write
paths:
  cache_dir: .cache
  output_dir: .
