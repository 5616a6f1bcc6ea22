defaults:
  - default
accelerator: gpu
devices: 1
max_time: null
