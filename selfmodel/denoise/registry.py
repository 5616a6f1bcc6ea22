"""The one registry of denoiser names: ``denoise=<name>`` → the class its config (``conf/denoise/<name>.yaml``)
builds. The configs, the report's labels and the name check all read it; a test keeps the config folder and this
table equal.
"""

from __future__ import annotations

#: ``denoise=`` option → ``_target_`` of its config (the class itself, not a re-export).
DENOISERS: dict[str, str] = {
    "none": "selfmodel.denoise.base.Identity",
    "wiener": "selfmodel.denoise.wiener.Wiener",
    "median": "selfmodel.denoise.median.Median",
    "nlm": "selfmodel.denoise.nlm.NLM",
    "median_iftsvm": "selfmodel.denoise.iftsvm.switching_median.IFTSVMSwitchingMedian",
    "nlm_iftsvm": "selfmodel.denoise.iftsvm.guided_nlm.IFTSVMGuidedNLM",
    "matched": "selfmodel.denoise.matched.MatchedDenoiser",
    "auto": "selfmodel.denoise.auto.AutoDenoiser",
}


def check_denoiser_name(name: str) -> str:
    """Return ``name`` if it is a known filter, else raise a one-line ValueError listing the allowed ones."""
    if name not in DENOISERS:
        raise ValueError(f"unknown denoiser {name!r}; allowed: {', '.join(DENOISERS)}")
    return name


def option_of_class() -> dict[str, str]:
    """Class name (last part of the target) → ``denoise=`` option, for results that recorded only the class."""
    return {target.rpartition(".")[2]: name for name, target in DENOISERS.items()}
