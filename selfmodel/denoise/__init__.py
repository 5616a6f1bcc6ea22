"""Differentiable denoisers, (B, C, H, W) in [0, 1] → same: Wiener, median, Non-Local Means, auto routing.

Layers, bottom up: :mod:`.tuned_file` (the tuned-parameter file, a leaf) and :mod:`.estimate` (blind level
estimates); the filters :mod:`.wiener`, :mod:`.median`, :mod:`.nlm`, :mod:`.iftsvm` (the IFT-SVM and the filters
it drives) and :mod:`.matched`; the detector :mod:`.detect` and the router :mod:`.auto`; on top the tuning
(:mod:`.tune`: its loss and command). :mod:`.registry` names them for ``denoise=``. The NLM function is
``selfmodel.denoise.nlm.nlm`` (not re-exported: the name would hide the module)."""

from selfmodel.denoise.base import Identity
from selfmodel.denoise.estimate import estimate_blur_sigma, estimate_noise_sigma, impulse_fraction
from selfmodel.denoise.median import Median, median_blend, median_filter
from selfmodel.denoise.nlm import NLM
from selfmodel.denoise.registry import DENOISERS, check_denoiser_name
from selfmodel.denoise.wiener import Wiener, gaussian_psf, wiener_deconvolve

__all__ = [
    "DENOISERS",
    "NLM",
    "Identity",
    "Median",
    "Wiener",
    "check_denoiser_name",
    "estimate_blur_sigma",
    "estimate_noise_sigma",
    "gaussian_psf",
    "impulse_fraction",
    "median_blend",
    "median_filter",
    "wiener_deconvolve",
]
