# No Lightning callbacks (train.py still stores the config in its checkpoint and writes last.ckpt at the end).
