# @package _global_
# python -m selfmodel.tasks task=damage ckpt_path=PATH variant=short_link [key=value ...]  (see docs/tasks.md)
# (the package line puts these keys at the top level of conf/task_command.yaml)
variant: short_link           # short_link | bent_link | no_end_effector
detect:
  n_calibration: 512          # intact held-out frames that set the threshold (64: ~1.4 % false alarms, docs/tasks.md)
  n_intact: 32                # intact stream before the switch (false alarms are counted here)
  n_damaged: 32               # damaged stream after the switch
  k: 4.0                      # threshold = mean + k * std of the calibration window means (3: 0.1 % false alarms, docs/tasks.md)
  window: 4                   # frames averaged per decision
  metric: mse                 # mse | iou (1 - IoU: does not shrink when damage removes robot pixels)
recover:
  frames: [10, 100, 1000]     # new damaged frames to fine-tune on
  max_steps: 400              # fine-tuning steps per count
  batch_size: 32
  lr: 1.0e-3
  lr_final: 1.0e-4
n_test: 64                    # damaged test frames the recovery is scored on
seed: 0
