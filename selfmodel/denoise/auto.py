"""``denoise=auto``: detect each image's corruption (:mod:`selfmodel.denoise.detect`) and route it to its filter.

blur → blind :class:`~selfmodel.denoise.wiener.Wiener` with the estimated σ; salt-and-pepper → the configured
sp filter (``conf/denoise/sp/``: the IFT-SVM switching median by default, the plain median with
``denoise/sp=median``); Gaussian noise → the configured Gaussian filter with the estimated σ (``conf/denoise/gauss/``:
:class:`~selfmodel.denoise.nlm.NLM` with a 7 × 7 search window by default, the IFT-SVM-guided NLM with
``denoise/gauss=nlm_iftsvm``, which ``pipeline=ours`` picks); none → x.
"""

from __future__ import annotations

import inspect

import torch
from torch import nn

from selfmodel.base.checks import check_image
from selfmodel.denoise.base import Identity
from selfmodel.denoise.detect import BLUR, GAUSS, NONE, SP, CorruptionDetector, Detection
from selfmodel.denoise.iftsvm.switching_median import IFTSVMSwitchingMedian
from selfmodel.denoise.nlm import NLM
from selfmodel.denoise.tuned_file import load_tuned
from selfmodel.denoise.wiener import Wiener

#: NLM search window of the router's Gaussian route (``denoise=nlm`` keeps 13): wider windows cost the learned
#: segmenter's masks in clutter, and 7 ties 5 on masks with more PSNR (``bench/nlm_window.py``, docs/denoise.md).
AUTO_NLM_SEARCH = 7


class AutoDenoiser(nn.Module):
    """``denoise=auto``: detect each image's corruption and route it to its filter with the estimated level.

    blur → ``wiener(x, sigma=estimated blur σ)``; sp → ``sp`` (default: the IFT-SVM switching median, 2.9–7.8 dB
    above the plain median on the benchmark, boundary F1 as good or better); gauss → ``gauss(x, sigma=estimated
    σ)``; none → x.

    Args:
        wiener, gauss: the blur and Gaussian-noise filters (defaults: blind :class:`Wiener`, :class:`NLM` with a
            ``AUTO_NLM_SEARCH`` = 7 search window). Any ``forward(x)`` module fits (e.g. the IFT-SVM-guided NLM,
            ``conf/denoise/gauss/``); one whose ``forward`` takes a second argument gets the detector's (B,) level
            there. The Gaussian filter is kept as ``self.nlm`` (its parameters' names in a tuned file).
        sp: the salt-and-pepper filter, kept as ``self.sp_filter`` (default: the shipped
            :class:`~selfmodel.denoise.iftsvm.switching_median.IFTSVMSwitchingMedian`; the config group
            ``conf/denoise/sp/`` picks it).
        detector: a :class:`CorruptionDetector` (default thresholds if ``None``).
        pass_level: hand the estimated level to the filters that take it (else they estimate it themselves).
        tuned_path: a file written by ``python -m selfmodel.denoise.tune denoise=auto`` (all sub-filters'
            parameters); each sub-filter's own config node also takes ``tuned_path``.

    ``forward(x)`` maps (B, C, H, W) in [0, 1] to the restored (B, C, H, W) in [0, 1]; the last
    :class:`Detection` is kept in ``self.last_detection`` (for ``test/detect_accuracy``), and :meth:`route`
    returns both.

    Example:
        >>> auto = AutoDenoiser()
        >>> auto(torch.ones(2, 3, 32, 32)).shape  # clean images pass unchanged
        torch.Size([2, 3, 32, 32])
    """

    def __init__(
        self,
        wiener: nn.Module | None = None,
        sp: nn.Module | None = None,
        gauss: nn.Module | None = None,
        detector: CorruptionDetector | None = None,
        pass_level: bool = True,
        tuned_path: str | None = None,
    ) -> None:
        super().__init__()
        if sp is not None and not isinstance(sp, nn.Module):  # e.g. the former string choice denoise.sp=median
            raise ValueError(
                f"denoise.sp must be a filter config; pick one with denoise/sp=median_iftsvm|median, got {sp!r}"
            )
        self.wiener = wiener if wiener is not None else Wiener()
        self.sp_filter = sp if sp is not None else IFTSVMSwitchingMedian()
        if gauss is not None and not isinstance(gauss, nn.Module):
            raise ValueError(
                f"denoise.gauss must be a filter config; pick one with denoise/gauss=nlm|nlm_iftsvm, got {gauss!r}"
            )
        self.nlm = gauss if gauss is not None else NLM(search_size=AUTO_NLM_SEARCH)
        self.detector = detector if detector is not None else CorruptionDetector()
        self.identity = Identity()
        self.pass_level = bool(pass_level)
        self._takes_level = {name: _takes_level(getattr(self, name)) for name in ("wiener", "nlm")}
        self.last_detection: Detection | None = None
        if tuned_path is not None:
            load_tuned(tuned_path, self)

    def route(self, x: torch.Tensor) -> tuple[torch.Tensor, Detection]:
        """The restored images and the :class:`Detection` they were routed by."""
        check_image(x)
        det = self.detector(x)
        parts, order = [], []
        for code in (NONE, BLUR, SP, GAUSS):
            idx = (det.kind == code).nonzero().flatten()
            if idx.numel() == 0:
                continue
            xs = x[idx]
            if code in (BLUR, GAUSS):
                name = "wiener" if code == BLUR else "nlm"
                f = getattr(self, name)
                ys = f(xs, det.level[idx]) if self.pass_level and self._takes_level[name] else f(xs)
            elif code == SP:
                ys = self.sp_filter(xs)
            else:
                ys = self.identity(xs)
            parts.append(ys)
            order.append(idx)
        # Each group back to its images' places: one gather, no per-image loop (differentiable).
        inverse = torch.argsort(torch.cat(order))
        return torch.cat(parts)[inverse], det

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y, det = self.route(x)
        self.last_detection = det
        return y


def _takes_level(module: nn.Module) -> bool:
    params = list(inspect.signature(module.forward).parameters.values())
    positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    return len(positional) >= 2 or any(p.kind == p.VAR_POSITIONAL for p in params)
