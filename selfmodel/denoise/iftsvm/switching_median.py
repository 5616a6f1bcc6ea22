"""IF-SVM switching median for salt-and-pepper noise (``denoise=median_iftsvm``).

An :class:`~selfmodel.denoise.iftsvm.svm.IFTSVM` impulse detector scores every pixel from its neighbourhood
(:func:`selfmodel.denoise.iftsvm.features.impulse_features`); only the pixels it flags are replaced, each by the
median of the unflagged pixels of the smallest window (3×3, 5×5, 7×7) that has any (an adaptive median, so
dense noise is handled), and the plain 7×7 median where even that window is all flagged. Only pixels with p
> 0.05 are candidates at all, which keeps the filter fast. The replacement is blended in
with weight w = sigmoid(sharpness·logit(p) + bias) of the detector's soft output p, so the output is
differentiable in the input and in ``sharpness`` and ``bias``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from selfmodel.base.checks import check_image
from selfmodel.denoise.iftsvm.blend import blend_weight
from selfmodel.denoise.iftsvm.features import flatten_features, impulse_features
from selfmodel.denoise.iftsvm.svm import IFTSVM, read_fitted

DEFAULT_FILE = "median_iftsvm.pt"
MODEL_NAME = "median_iftsvm-v1"
WINDOWS = (3, 5, 7)


def impulse_probability(x: torch.Tensor, svm: IFTSVM) -> torch.Tensor:
    """Detector soft output p (B, 1, H, W) in [0, 1] for x (B, C, H, W) in [0, 1] (class +1 = impulse)."""
    B, _, H, W = x.shape
    return svm.predict_proba(flatten_features(impulse_features(x))).view(B, 1, H, W)


def adaptive_replacement(x: torch.Tensor, flagged: torch.Tensor, candidates: torch.Tensor) -> torch.Tensor:
    """Replacement values at the candidate pixels, the input elsewhere.

    Each candidate gets, per channel, the median of the unflagged pixels of the smallest window in ``WINDOWS``
    that has any (reflect border), or the plain median of the largest window when all of it is flagged.

    Args:
        x: (B, C, H, W); flagged, candidates: (B, 1, H, W) bool.

    Returns:
        (B, C, H, W), equal to x outside the candidates; differentiable in x (each value is one input pixel).
    """
    B, C, H, W = x.shape
    r = WINDOWS[-1] // 2
    xp = F.pad(x, (r, r, r, r), mode="reflect")
    fp = F.pad(flagged.to(x.dtype), (r, r, r, r), mode="reflect")[:, 0] > 0.5
    b, i, j = torch.nonzero(candidates[:, 0], as_tuple=True)
    if b.numel() == 0:
        return x
    off = torch.arange(-r, r + 1, device=x.device)
    rows = (i[:, None] + r + off[None, :])[:, :, None]  # (n, k, 1)
    cols = (j[:, None] + r + off[None, :])[:, None, :]  # (n, 1, k)
    bb = b[:, None, None]
    vals = xp.permute(0, 2, 3, 1)[bb, rows, cols]  # (n, k, k, C)
    bad = fp[bb, rows, cols]  # (n, k, k)
    n, k = b.numel(), 2 * r + 1
    # Smallest window first: only the candidates whose window is all flagged go on to the next (at p = 0.3
    # that is 0.3⁹ of them after 3×3), so each median is taken once, over as few pixels as needed.
    out = vals.new_zeros(n, C)
    todo = torch.arange(n, device=x.device)
    for size in WINDOWS:
        lo, hi = r - size // 2, r + size // 2 + 1
        v = vals[todo, lo:hi, lo:hi].reshape(-1, size * size, C)
        m = bad[todo, lo:hi, lo:hi].reshape(-1, size * size, 1)
        ok = (~m).any(dim=1)[:, 0]
        if bool(ok.any()):
            v, m = v[ok], m[ok]
            med = torch.nanmedian(torch.where(m, torch.full_like(v, float("nan")), v), dim=1).values
            out = out.index_put((todo[ok],), med)
        todo = todo[~ok]
        if todo.numel() == 0:
            break
    if todo.numel():  # every pixel of the largest window flagged: its plain median
        out = out.index_put((todo,), torch.median(vals[todo].reshape(-1, k * k, C), dim=1).values)
    return x.permute(0, 2, 3, 1).index_put((b, i, j), out).permute(0, 3, 1, 2)


def switching_median(x: torch.Tensor, p: torch.Tensor, sharpness: torch.Tensor, bias: torch.Tensor,
                     threshold: float = 0.5, candidate: float = 0.05) -> torch.Tensor:
    """Replace the pixels the detector flags.

    Args:
        x: (B, C, H, W) in [0, 1].
        p: (B, 1, H, W) impulse probability in [0, 1]. Pixels with p > ``threshold`` do not count as median
            sources; only pixels with p > ``candidate`` can change.
        sharpness, bias: blend parameters (scalar tensors).

    Returns:
        (B, C, H, W) in [0, 1].
    """
    rep = adaptive_replacement(x, p.detach() > threshold, p.detach() > candidate)
    w = blend_weight(p, sharpness, bias)
    return (x + w * (rep - x)).clamp(0.0, 1.0)


class IFTSVMSwitchingMedian(nn.Module):
    """``denoise=median_iftsvm``: forward(x (B, 3, H, W) in [0, 1]) -> same.

    Args:
        weights: fitted model file from ``python -m selfmodel.denoise.iftsvm.fit``, "default" for the
            shipped one, None for an unfitted module (to fit).
        threshold: detector probability above which a pixel does not count as a median source.
        candidate: detector probability above which a pixel may be replaced at all.
    """

    def __init__(
        self, weights: str | None = "default", threshold: float = 0.5, candidate: float = 0.05
    ) -> None:
        super().__init__()
        if not 0.0 < threshold < 1.0:
            raise ValueError(f"denoise.threshold must be in (0, 1), got {threshold}")
        if not 0.0 < candidate <= threshold:
            raise ValueError(f"denoise.candidate must be in (0, threshold={threshold}], got {candidate}")
        self.threshold, self.candidate = threshold, candidate
        self.svm = IFTSVM(kernel="rbf")
        self.sharpness = nn.Parameter(torch.tensor(1.0))
        self.bias = nn.Parameter(torch.tensor(0.0))
        if weights is not None:
            _, state = read_fitted(weights, MODEL_NAME, DEFAULT_FILE)  # its config is empty: all is in the state
            self.load_state_dict(state, strict=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        check_image(x)
        if not self.svm.fitted:
            raise ValueError("IFTSVMSwitchingMedian has no fitted detector: pass weights=PATH or fit it")
        return switching_median(x, impulse_probability(x, self.svm), self.sharpness, self.bias,
                                self.threshold, self.candidate)
