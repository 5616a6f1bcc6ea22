# hydra/launcher=slurm: submitit_slurm (the hydra-submitit-launcher plugin) with the study's resources, one SLURM
# array task per grid job. The grid jobs themselves are unchanged: each runs at one thread (num_threads=1), as on
# 2 cores with joblib. Override any of these on the command line (hydra.launcher.partition=gpu, ...) or run
# hydra/launcher=submitit_slurm for the plugin's own defaults.
defaults:
  - submitit_slurm

timeout_min: 90         # a converged grid job (6,000 steps, 500 test poses) takes ~15 min at one thread;
                        # the first scene job of a seed also renders its frames (docs/study.md)
cpus_per_task: 2        # the network on one core, the data worker and the renderer on the other
mem_gb: 8               # a grid job peaks near 2 GB (2,000 kept training frames, the scoring renders)
gpus_per_node: 0        # CPU jobs: the self-model is sized for a CPU (trainer=gpu for a GPU node)
tasks_per_node: 1
nodes: 1
array_parallelism: 64   # grid jobs running at once
partition: null         # the cluster's default partition
