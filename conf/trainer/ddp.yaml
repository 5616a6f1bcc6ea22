# Several GPUs on one node with DistributedDataParallel.
defaults:
  - default
accelerator: gpu
devices: -1
strategy: ddp
max_time: null
