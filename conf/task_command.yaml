# python -m selfmodel.tasks task=trajectory|damage ckpt_path=PATH [key=value ...]  (docs/tasks.md)
# The chosen conf/task/<task>.yaml lands at the top level, so its keys are overridden as they are named there
# (spiral.radius=0.04, recover.frames=[10,100]).
defaults:
  - task: trajectory
  - _self_

ckpt_path: null   # a checkpoint written by train.py (model=ffksm)
out_dir: null     # where task_<task>.json and its figure go (null: the checkpoint's run folder)
cache_dir: null   # the render cache (null: the checkpoint's own)
