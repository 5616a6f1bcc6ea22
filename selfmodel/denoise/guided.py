"""The IFT-SVM-guided filters (``denoise=nlm_iftsvm`` and ``denoise=median_iftsvm``), in one place.

- :class:`IFTSVMGuidedNLM` (:mod:`selfmodel.denoise.guided_nlm`): NLM at two strengths blended per pixel by
  an intuitionistic fuzzy twin SVM's soft output.
- :class:`IFTSVMSwitchingMedian` (:mod:`selfmodel.denoise.switching_median`): an IFT-SVM impulse detector
  feeding an adaptive switching median.

Both load the fitted model shipped in ``selfmodel/denoise/weights`` by default; refit it with
``python -m selfmodel.denoise.fit_guided``.
"""

from selfmodel.denoise.guided_nlm import IFTSVMGuidedNLM, NLMPair, blend_weight, guided_nlm
from selfmodel.denoise.iftsvm import IFTSVM, WEIGHTS_DIR, load_fitted, save_fitted
from selfmodel.denoise.switching_median import (
    IFTSVMSwitchingMedian,
    adaptive_replacement,
    impulse_probability,
    switching_median,
)

__all__ = [
    "IFTSVM",
    "WEIGHTS_DIR",
    "IFTSVMGuidedNLM",
    "IFTSVMSwitchingMedian",
    "NLMPair",
    "adaptive_replacement",
    "blend_weight",
    "guided_nlm",
    "impulse_probability",
    "load_fitted",
    "save_fitted",
    "switching_median",
]
