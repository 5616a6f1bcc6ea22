# Offline unless a wandb key is configured (WANDB_API_KEY or `wandb login`); sync later with `wandb sync`.
csv:
  _target_: lightning.pytorch.loggers.CSVLogger
  save_dir: ${paths.output_dir}
  name: csv
  version: ""
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  project: robust-selfmodel
  save_dir: ${paths.output_dir}
  offline: auto
  group: ${task_name}
  job_type: ${model.kind}
