"""IFT-SVM-guided Non-Local Means (``denoise=nlm_iftsvm``).

NLM runs at two strengths, h = ``h_low``·σ (keeps detail) and h = ``h_high``·σ (smooths more). Per pixel, an
:class:`~selfmodel.denoise.iftsvm.svm.IFTSVM` trained on simulated robot images decides from neighbourhood
features (:func:`selfmodel.denoise.iftsvm.features.nlm_features`) which output is locally better; its soft output
p₊ (class +1 = "the weak filter wins") becomes the blend weight w = sigmoid(sharpness·logit(p₊) + bias), and
the output is w·low + (1 − w)·high. ``sharpness`` and ``bias`` are parameters (fitted at training time,
tunable by gradient).
"""

from __future__ import annotations

import torch
from torch import nn

from selfmodel.base.checks import check_image, check_odd
from selfmodel.denoise.estimate import estimate_noise_sigma
from selfmodel.denoise.iftsvm.blend import blend_weight
from selfmodel.denoise.iftsvm.features import flatten_features, nlm_features, sure_map
from selfmodel.denoise.iftsvm.svm import IFTSVM, read_fitted
from selfmodel.denoise.nlm import nlm_strengths

DEFAULT_FILE = "nlm_iftsvm.pt"
MODEL_NAME = "nlm_iftsvm-v1"
PROBE_SEED = 1234
_EPS_FRACTION = 0.05


def _checked_sigma(x: torch.Tensor, sigma: float | torch.Tensor | None) -> torch.Tensor:
    """(B,) noise std in [0, 1] units: the given one (0–255, scalar or (B,)) or the per-image estimate."""
    if sigma is None:
        return estimate_noise_sigma(x).to(x.dtype).clamp_min(1.0) / 255.0
    s = torch.as_tensor(sigma, dtype=x.dtype, device=x.device).detach().reshape(-1)
    if s.numel() not in (1, x.shape[0]) or not bool((s > 0).all()):
        raise ValueError(f"sigma must be > 0 (0-255 units), a scalar or one per image, got {s.tolist()}")
    return s.expand(x.shape[0]) / 255.0


class NLMPair(nn.Module):
    """The two NLM outputs, their windowed SUREs and the per-pixel features for one batch.

    ``forward(x, sigma=None)`` with x (B, C, H, W) in [0, 1] and sigma in 0–255 units (None: estimated)
    returns a dict with ``low``, ``high`` (B, C, H, W), ``sure_low``, ``sure_high`` (B, 1, H, W), ``features``
    (B, F, H, W) and ``sigma`` (B,) in [0, 1] units. The SURE divergence probe is a fixed-seed Rademacher
    field, so the features are deterministic.
    """

    def __init__(
        self,
        h_low: float = 0.5,
        h_high: float = 1.0,
        patch_size: int = 5,
        search_size: int = 11,
        sure_window: int = 9,
        feature_window: int = 5,
    ) -> None:
        super().__init__()
        if not 0 < h_low < h_high:
            raise ValueError(f"need 0 < h_low < h_high, got h_low={h_low}, h_high={h_high}")
        check_odd("sure_window", sure_window, minimum=9)
        self.h_low, self.h_high = h_low, h_high
        self.patch_size, self.search_size = patch_size, search_size
        self.sure_window, self.feature_window = sure_window, feature_window

    def _nlm_pair(self, x: torch.Tensor, sigma: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        # One patch-distance computation serves both strengths; nlm takes h and sigma in 0–255 units.
        h = torch.stack([self.h_low * sigma, self.h_high * sigma], dim=1) * 255.0
        both = nlm_strengths(x, h, self.patch_size, self.search_size, sigma * 255.0)
        return both[:, 0], both[:, 1]

    def forward(self, x: torch.Tensor, sigma: float | torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        s = _checked_sigma(x, sigma)
        low, high = self._nlm_pair(x, s)
        g = torch.Generator(device="cpu").manual_seed(PROBE_SEED)
        probe = torch.randint(0, 2, x.shape, generator=g).to(x) * 2 - 1
        eps = _EPS_FRACTION * s
        with torch.no_grad():
            low_p, high_p = self._nlm_pair(x + eps.view(-1, 1, 1, 1) * probe, s)
        sure_low = sure_map(x, low, low_p, probe, eps, s, self.sure_window)
        sure_high = sure_map(x, high, high_p, probe, eps, s, self.sure_window)
        feats = nlm_features(x, low, high, sure_low, sure_high, s, self.feature_window)
        return {
            "low": low,
            "high": high,
            "sure_low": sure_low,
            "sure_high": sure_high,
            "features": feats,
            "sigma": s,
        }


def guided_nlm(
    x: torch.Tensor,
    pair: NLMPair,
    svm: IFTSVM,
    sharpness: torch.Tensor,
    bias: torch.Tensor,
    sigma: float | torch.Tensor | None = None,
) -> torch.Tensor:
    """IFT-SVM-guided NLM of x (B, C, H, W) in [0, 1] -> same; sigma in 0–255 units or None (estimated)."""
    out = pair(x, sigma)
    B, _, H, W = x.shape
    p = svm.predict_proba(flatten_features(out["features"])).view(B, 1, H, W)
    w = blend_weight(p, sharpness, bias)
    return (w * out["low"] + (1 - w) * out["high"]).clamp(0.0, 1.0)


class IFTSVMGuidedNLM(nn.Module):
    """``denoise=nlm_iftsvm``: forward(x (B, 3, H, W) in [0, 1]) -> same, differentiable in x, sharpness,
    bias.

    Args:
        weights: fitted model file written by ``python -m selfmodel.denoise.iftsvm.fit``, "default" for the
            shipped one, None for an unfitted module (to fit). The file fixes the NLM settings the classifier
            was trained with.
        sigma: noise std in 0–255 units, None to estimate it per image.
    """

    def __init__(self, weights: str | None = "default", sigma: float | None = None) -> None:
        super().__init__()
        if sigma is not None and not sigma > 0:
            raise ValueError(f"denoise.sigma must be > 0 (0-255 units) or null, got {sigma}")
        self.sigma = sigma
        self.pair = NLMPair()
        self.svm = IFTSVM()
        self.sharpness = nn.Parameter(torch.tensor(1.0))
        self.bias = nn.Parameter(torch.tensor(0.0))
        if weights is not None:
            config, state = read_fitted(weights, MODEL_NAME, DEFAULT_FILE)
            self.pair = NLMPair(**config)  # the NLM settings the classifier was fitted with
            self.load_state_dict(state, strict=True)

    def pair_config(self) -> dict:
        p = self.pair
        return {
            "h_low": p.h_low,
            "h_high": p.h_high,
            "patch_size": p.patch_size,
            "search_size": p.search_size,
            "sure_window": p.sure_window,
            "feature_window": p.feature_window,
        }

    def forward(self, x: torch.Tensor, sigma: torch.Tensor | None = None) -> torch.Tensor:
        """Denoise x (B, C, H, W) in [0, 1]; ``sigma`` (B,) in 0–255 overrides the configured/estimated σ."""
        check_image(x)
        if not self.svm.fitted:
            raise ValueError("IFTSVMGuidedNLM has no fitted classifier: pass weights=PATH or fit it first")
        s = self.sigma if sigma is None else sigma
        return guided_nlm(x, self.pair, self.svm, self.sharpness, self.bias, s)
