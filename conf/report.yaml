# python -m selfmodel.report sweep_dir=DIR [out_dir=DIR] [figures_dir=DIR] [wandb=PROJECT]  (docs/report.md)
sweep_dir: ???     # a Hydra multirun folder (train.py -m ...) or a folder of them
out_dir: null      # where the report goes (null: SWEEP_DIR/report)
figures_dir: null  # also copy every figure here as study_<name>.png (docs/figures: the figures the docs show)
wandb: null        # a wandb project: log the main table and the claims to a run there (offline without a key)
