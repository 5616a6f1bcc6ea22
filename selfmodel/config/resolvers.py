"""The config's own interpolation resolvers, registered once with OmegaConf by :func:`register_resolvers`.

``${add:a,b,...}``: the sum of integers, e.g. the study presets' data stream ``data.seed: ${add:${seed},1000}``
(every pose, background, scene and corruption of a grid job drawn from a stream the shipped segmenter never saw,
while ``seed`` still seeds the model: docs/study.md).

Example:
    >>> from omegaconf import OmegaConf
    >>> register_resolvers()
    >>> OmegaConf.create({"seed": 2, "data": {"seed": "${add:${seed},1000}"}}).data.seed
    1002
"""

from __future__ import annotations

from omegaconf import OmegaConf


def add(*values: int | str) -> int:
    """The sum of integer values (``int`` or their text); a value that is no integer is a ValueError."""
    total = 0
    for value in values:
        if isinstance(value, bool) or not str(value).lstrip("-").isdigit():
            raise ValueError(f"${{add:...}} takes integers, got {value!r}")
        total += int(value)
    return total


def register_resolvers() -> None:
    """Register :func:`add` as ``add`` (once; a second call is a no-op)."""
    if not OmegaConf.has_resolver("add"):
        OmegaConf.register_new_resolver("add", add)


__all__ = ["add", "register_resolvers"]
