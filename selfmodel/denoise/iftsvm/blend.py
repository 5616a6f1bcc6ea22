"""The soft switch both IFT-SVM-guided filters share: a classifier's probability turned into a blend weight.

``w = sigmoid(sharpness · logit(p) + bias)``: sharpness 1 and bias 0 give w = p; larger sharpness makes the
switch harder, bias moves it. Both guided filters (:mod:`.guided_nlm`, :mod:`.switching_median`) and their
fitting (:mod:`.fit`) use it, so it lives apart from either.
"""

from __future__ import annotations

import torch


def blend_weight(p: torch.Tensor, sharpness: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """w = sigmoid(sharpness · logit(p) + bias) of p in [0, 1] (clamped away from 0 and 1), any shape → same.

    Example:
        >>> float(blend_weight(torch.tensor(0.8), torch.tensor(1.0), torch.tensor(0.0)))  # doctest: +ELLIPSIS
        0.8...
    """
    p = p.clamp(1e-4, 1 - 1e-4)
    return torch.sigmoid(sharpness * torch.log(p / (1 - p)) + bias)
