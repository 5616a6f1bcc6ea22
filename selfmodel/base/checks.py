"""Shape and value checks shared by the image operations, each raising the project's one-line ``ValueError``.

A leaf module (it imports only torch): the corruptions, the filters, the metrics and the scene and sensor
settings validate their inputs the same way, so a bad value reads the same wherever it is caught, and the
message names what was given (``name`` is the full config key where one exists, e.g. ``denoise.patch_size``).

Example:
    >>> check_odd("denoise.patch_size", 3)
    3
    >>> check_odd("denoise.patch_size", 4)
    Traceback (most recent call last):
    ...
    ValueError: denoise.patch_size must be an odd integer >= 1, got 4
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import fields

import torch


def check_odd(name: str, value: object, minimum: int = 1) -> int:
    """``value`` as an int if it is an odd integer >= ``minimum`` (bools refused), else a one-line ValueError."""
    try:
        ok = not isinstance(value, bool) and int(value) == value and int(value) >= minimum and int(value) % 2 == 1
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"{name} must be an odd integer >= {minimum}, got {value}")
    return int(value)


def check_image(x: object, floating: bool = True) -> torch.Tensor:
    """``x`` if it is a (B, C, H, W) tensor (floating, when ``floating``), else a one-line ValueError."""
    if not isinstance(x, torch.Tensor) or x.ndim != 4:
        shape = tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
        raise ValueError(f"expected an image batch of shape (B, C, H, W), got {shape}")
    if floating and not x.is_floating_point():
        raise ValueError(f"expected a floating image in [0, 1], got dtype {x.dtype}")
    return x


def check_pair(pred: torch.Tensor, target: torch.Tensor, name: str = "image") -> None:
    """One-line ValueError unless ``pred`` and ``target`` are (B, C, H, W) of one shape."""
    if pred.ndim != 4 or pred.shape != target.shape:
        raise ValueError(
            f"{name}s must be (B, C, H, W) of one shape, got {tuple(pred.shape)} and {tuple(target.shape)}"
        )


def check_nonnegative(name: str, value: object) -> float:
    """``value`` as a float if it is finite and >= 0, else a one-line ValueError."""
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        v = float("nan")
    if not math.isfinite(v) or v < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value}")
    return v


def check_in_range(name: str, value: object, lo: float, hi: float) -> float:
    """``value`` as a float if ``lo <= value <= hi`` (bools refused), else a one-line ValueError."""
    try:
        v = float("nan") if isinstance(value, bool) else float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        v = float("nan")
    if not lo <= v <= hi:
        raise ValueError(f"{name} must be in [{lo:g}, {hi:g}], got {value}")
    return v


def check_range_pair(name: str, value: object, low: float = -math.inf, high: float = math.inf) -> tuple[float, float]:
    """``value`` as ``(a, b)`` floats if it is a two-number sequence with ``low <= a <= b <= high`` (a string or
    bools refused), else a one-line ValueError naming ``name``.

    Example:
        >>> check_range_pair("background.sensor.gamma", [1.8, 2.6], 0.5, 4)
        (1.8, 2.6)
    """
    try:
        if isinstance(value, str) or any(isinstance(v, bool) for v in value):  # type: ignore[union-attr]
            raise TypeError
        a, b = (float(v) for v in value)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a [low, high] pair, got {value!r}") from None
    if not (low <= a <= b <= high):
        raise ValueError(f"{name} = [{a}, {b}] must satisfy {low} <= low <= high <= {high}")
    return a, b


def check_names(name: str, value: object, allowed: tuple[str, ...]) -> tuple[str, ...]:
    """``value`` as a tuple of strings if it is a list of names out of ``allowed`` (a bare string refused: it
    would read as letters), else a one-line ValueError naming ``name`` and the allowed names.

    Example:
        >>> check_names("background.scene.arm_colours", ["black"], ("black", "white"))
        ('black',)
    """
    if isinstance(value, str) or not hasattr(value, "__iter__"):
        raise ValueError(f"{name} must be a list of {', '.join(allowed)}, got {value!r}")
    names = tuple(str(c) for c in value)  # type: ignore[union-attr]
    bad = [c for c in names if c not in allowed]
    if bad:
        raise ValueError(f"{name}: unknown {bad[0]!r}; allowed: {', '.join(allowed)}")
    return names


def dataclass_settings(cls: type, values: Mapping | None, key: str, what: str) -> dict:
    """``values`` (a config mapping, every key optional) as keyword arguments of the dataclass ``cls``; a key
    that is not one of its fields raises one ValueError naming ``key.<name>`` and the allowed ones.

    Example:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class Light:
        ...     intensity: float = 1.0
        >>> dataclass_settings(Light, {"intensity": 0.5}, "background.light", "a light setting")
        {'intensity': 0.5}
    """
    values = dict(values or {})
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"{key}.{unknown[0]} is not {what}; allowed: {', '.join(sorted(known))}")
    return values
