# Main config. Each group is an axis of the study:
#   data (where frames come from), model (what is trained), noise (corruption), background,
#   denoise, segment (the image-to-mask pipeline), trainer, callbacks, logger; pipeline and experiment are presets.
defaults:
  # _self_ first: the groups below (experiment presets above all) may override this file's values
  - _self_
  - data: sim
  - noise: none
  # a named corruption and level (conf/corruption/), for sweeping type and level as one axis
  - corruption: null
  - background: white
  - denoise: none
  - segment: color
  - trainer: default
  - callbacks: default
  - logger: csv
  # model after the axes above: a model's config may change their defaults (model=segmenter trains in clutter).
  - model: ffksm
  - pipeline: null
  - experiment: null

seed: 0
# CPU threads for torch (null: torch's default). Small networks on 2 cores often run faster with 1.
num_threads: null
# train.py: resume from this checkpoint; evaluate.py: the checkpoint to score.
ckpt_path: null
# A self-model's checkpoint is used only on the robot, joints, camera and data it was trained on. true: also on a
# damaged variant of that arm (data.variant), to score or fine-tune it on the damage on purpose.
ckpt_on_damaged: false
task_name: ${model.kind}
# Downstream tasks (docs/tasks.md) run on the self-model after it is scored, their task/... keys added to
# metrics.json: e.g. tasks.run=[trajectory,damage]. tasks.corruptions: only in jobs of these grid cells
# (corruption= options, which set corruption_name); tasks.trajectory / tasks.damage: overrides of conf/task/<task>.yaml.
tasks:
  run: []
  corruptions: null
  trajectory: {}
  damage: {}
# The value train.py returns to Hydra (for sweepers that optimise).
optimized_metric: test/mask_mse

paths:
  output_dir: ${hydra:runtime.output_dir}
  # the render cache: $SELFMODEL_CACHE when set and not blank (~ and $VAR expanded), else .cache in the launch folder
  cache_dir: ${selfmodel_cache:${hydra:runtime.cwd}/.cache}

hydra:
  # The run records Hydra's .hydra/ itself (selfmodel.run.folder.write_run_config), only once the config was checked
  # and the run built: a failed run never rewrites the record of a finished one.
  output_subdir: null
  callbacks:
    # a sweep's exit code is the number of its failed jobs (selfmodel/run/sweep_status.py)
    sweep_status:
      _target_: selfmodel.run.sweep_status.SweepStatus
  run:
    dir: outputs/${task_name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    # Re-run a sweep with the same hydra.sweep.dir to fill in only the jobs that are missing or failed.
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${job_dirname:${hydra.job.override_dirname}}
  # One line per event on the terminal, just the message; train.log in the run folder keeps time and source.
  job_logging:
    formatters:
      message:
        format: "%(message)s"
    handlers:
      console:
        formatter: message
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [hydra.sweep.dir, hydra/launcher, hydra.launcher.n_jobs]
