"""The IFT-SVM and the filters it drives (``denoise=nlm_iftsvm``, ``denoise=median_iftsvm``).

- :mod:`.svm`: the intuitionistic fuzzy twin SVM and its fitted-file format (shipped files in
  ``selfmodel/denoise/weights``);
- :mod:`.features`: per-pixel neighbourhood features; :mod:`.blend`: probability → blend weight;
- :mod:`.guided_nlm`: NLM at two strengths blended per pixel by the SVM's soft output;
- :mod:`.switching_median`: an SVM impulse detector feeding an adaptive switching median;
- :mod:`.scenes` and :mod:`.fit`: training scenes, fitting and the command ``python -m selfmodel.denoise.iftsvm.fit``.
"""
