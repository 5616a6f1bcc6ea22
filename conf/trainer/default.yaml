# A CPU-sized run: stops at max_steps or max_time, whichever comes first.
_target_: lightning.pytorch.Trainer
accelerator: cpu
devices: 1
max_steps: 20000          # the time limit ends a CPU run (empty-space skipping made ~4,000 steps too few)
max_time: "00:00:10:00"
max_epochs: -1
val_check_interval: 1000
check_val_every_n_epoch: null
num_sanity_val_steps: 0
log_every_n_steps: 25
enable_progress_bar: true
enable_model_summary: false
deterministic: false
gradient_clip_val: null
