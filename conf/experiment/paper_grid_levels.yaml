# @package _global_
# The level sweep: where does corruption's rise over the clean error reach the paper's 3x, under each scoring
# protocol (the clean truth; the masks the pipeline makes of the corrupted test images)? paper_grid_converged's
# jobs on the white wall, every corruption up to s&p p 0.3, blur sigma 4 and Gaussian sigma 75, three seeds.
#   python train.py experiment=paper_grid_levels hydra.sweep.dir=multirun/levels \
#     hydra/launcher=joblib hydra.launcher.n_jobs=2
#   python -m selfmodel.report sweep_dir=multirun/levels    # the level_<corruption> figures: both protocols
defaults:
  - paper_grid_converged
  - _self_

hydra:
  sweeper:
    params:
      corruption: clean,sp_05,sp_10,sp_20,sp_30,blur_1,blur_2,blur_3,blur_4,gauss_15,gauss_25,gauss_50,gauss_75
      background: white
      pipeline: ffksm,ffksm_denoised,ours
      seed: 0,1,2

tasks:
  run: []
