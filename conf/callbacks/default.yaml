# The Lightning callbacks of a training run, one named entry each (as in lightning-hydra-template). Add one with
# +callbacks.NAME={_target_: ...}; drop one with ~callbacks.NAME; callbacks=none for none of them.
# Lightning's ModelCheckpoint, each step's checkpoint written once that step's rows are logged (docs/safety.md)
model_checkpoint:
  _target_: selfmodel.training.checkpoint_writing.StepCheckpoint
  dirpath: ${paths.output_dir}/checkpoints   # an interrupted run resumes from last.ckpt here
  save_last: true
  save_top_k: 0
  every_n_train_steps: 500
lr_monitor:                                  # left out when no logger is configured (logger=none)
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
progress_bar:                                # the budget bar; left out with trainer.enable_progress_bar=false
  _target_: selfmodel.training.progress.BudgetProgressBar
  refresh_rate: 5
