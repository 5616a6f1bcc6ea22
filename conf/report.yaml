# python -m selfmodel.report sweep_dir=DIR [out_dir=DIR]  (docs/report.md)
sweep_dir: ???    # a Hydra multirun folder (train.py -m ...) or a folder of them
out_dir: null     # where the report goes (null: SWEEP_DIR/report)
