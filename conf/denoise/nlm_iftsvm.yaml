# IFT-SVM-guided Non-Local Means: NLM at h = 0.5 sigma and 1.0 sigma, blended per pixel by the soft output of an
# intuitionistic fuzzy twin SVM trained on simulated robot images (python -m selfmodel.denoise.iftsvm.fit).
# weights: "default" = the shipped selfmodel/denoise/weights/nlm_iftsvm.pt, or a path to a refitted file.
# sigma: Gaussian noise sigma in 0-255 units, null = estimated per image.
_target_: selfmodel.denoise.iftsvm.guided_nlm.IFTSVMGuidedNLM
weights: default
sigma: null
