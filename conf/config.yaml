# Main config. Each group is an axis of the study:
#   data (where frames come from), model (what is trained), noise (corruption), background,
#   denoise, segment (the image-to-mask pipeline), trainer, logger; pipeline and experiment are presets.
defaults:
  - data: sim
  - noise: none
  # a named corruption and level (conf/corruption/), for sweeping type and level as one axis
  - corruption: null
  - background: white
  - denoise: none
  - segment: color
  - trainer: default
  - logger: csv
  # model after the axes above: a model's config may change their defaults (model=segmenter trains in clutter).
  - model: ffksm
  - pipeline: null
  - experiment: null
  - _self_

seed: 0
# CPU threads for torch (null: torch's default). Small networks on 2 cores often run faster with 1.
num_threads: null
# train.py: resume from this checkpoint; evaluate.py: the checkpoint to score.
ckpt_path: null
task_name: ${model.kind}
# The value train.py returns to Hydra (for sweepers that optimise).
optimized_metric: test/mask_mse

paths:
  output_dir: ${hydra:runtime.output_dir}
  cache_dir: ${oc.env:SELFMODEL_CACHE,${hydra:runtime.cwd}/.cache}

hydra:
  run:
    dir: outputs/${task_name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    # Re-run a sweep with the same hydra.sweep.dir to fill in only the jobs that are missing or failed.
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${job_dirname:${hydra.job.override_dirname}}
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [hydra.sweep.dir, hydra/launcher, hydra.launcher.n_jobs]
