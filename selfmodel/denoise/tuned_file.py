"""The tuned-parameter file: what ``python -m selfmodel.denoise.tune`` writes and ``denoise.tuned_path=PATH`` loads.

A leaf of the denoise package (it imports only torch and two small utilities): every filter that takes
``tuned_path`` imports it at the top, while the tuning itself (its loss, the command, the colour segmenter the
loss uses) sits above the filters in :mod:`selfmodel.denoise.tune`.

A file is ``torch.save`` of ``{"class", "state", "settings", "meta"}`` (plus the tuning losses): the filter's
class path, its tunable tensors by parameter name, the fixed settings they depend on
(:data:`STRUCTURAL_SETTINGS`) and what the command was run with. Files written before a class moved or a
submodule was renamed still load (:data:`RENAMED`).
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, field

import torch
from torch import nn

from selfmodel.base.atomic import atomic_write_bytes
from selfmodel.training.checkpoints import nested_differences


@dataclass
class TuneResult:
    """Fitted parameters (``state``: the tunable tensors by name) and the loss before, per step and after."""

    state: dict[str, torch.Tensor]
    loss_before: float
    loss_after: float
    history: list[float] = field(default_factory=list)


def tunable_parameters(denoiser: nn.Module) -> dict[str, nn.Parameter]:
    params = {n: p for n, p in denoiser.named_parameters() if p.requires_grad}
    if not params:
        raise ValueError(f"{type(denoiser).__name__} has no tunable parameters")
    return params


def _class_name(denoiser: nn.Module) -> str:
    return f"{type(denoiser).__module__}.{type(denoiser).__qualname__}"


#: Fixed (untuned) settings a tuned parameter depends on: an NLM h tuned with one search window does not carry
#: over to another, so a file records them and loading into a filter with other settings is refused.
STRUCTURAL_SETTINGS = ("patch_size", "search_size", "kernel_size")


def structural_settings(denoiser: nn.Module) -> dict[str, dict[str, int]]:
    """{submodule name ("" for the filter itself): {setting: value}} of :data:`STRUCTURAL_SETTINGS`."""
    out = {}
    for name, module in denoiser.named_modules():
        found = {k: int(getattr(module, k)) for k in STRUCTURAL_SETTINGS if isinstance(getattr(module, k, None), int)}
        if found:
            out[name] = found
    return out


def save_tuned(
    path: str | os.PathLike, denoiser: nn.Module, result: TuneResult | None = None, meta: dict | None = None
) -> None:
    """Write the denoiser's tunable parameters (and the tuning losses) atomically with ``torch.save``.

    ``meta`` (plain str/int/float/bool/list/dict values) is stored beside them, e.g. what the command was
    run with and the scores it measured; ``meta["denoise"]`` names the filter in error messages."""
    payload = {
        "class": _class_name(denoiser),
        "state": {n: p.detach().cpu().clone() for n, p in tunable_parameters(denoiser).items()},
        "settings": structural_settings(denoiser),
        "meta": dict(meta or {}),
    }
    if result is not None:
        payload.update(loss_before=result.loss_before, loss_after=result.loss_after, history=result.history)
    buf = io.BytesIO()
    torch.save(payload, buf)
    atomic_write_bytes(path, buf.getvalue())


#: Tuned files that name a filter by an older class path: that path -> (the class path, {submodule prefix in the
#: file: the module's}); ``denoise=auto``'s salt-and-pepper filter appears there as ``median`` (``sp_filter``).
RENAMED: dict[str, tuple[str, dict[str, str]]] = {
    "selfmodel.denoise.detect.AutoDenoiser": ("selfmodel.denoise.auto.AutoDenoiser", {"median": "sp_filter"}),
}


def _renamed(name: str, prefixes: dict[str, str]) -> str:
    head, dot, rest = name.partition(".")
    return prefixes.get(head, head) + dot + rest if dot else prefixes.get(name, name)


def upgrade_payload(payload: dict) -> dict:
    """``payload`` with :data:`RENAMED` classes and parameter/submodule names moved to the current ones."""
    if payload["class"] not in RENAMED:
        return payload
    cls, prefixes = RENAMED[payload["class"]]
    out = dict(payload, **{"class": cls})
    out["state"] = {_renamed(k, prefixes): v for k, v in payload["state"].items()}
    if isinstance(payload.get("settings"), dict):
        out["settings"] = {_renamed(k, prefixes): v for k, v in payload["settings"].items()}
    return out


def read_tuned(path: str | os.PathLike) -> dict:
    """The payload :func:`save_tuned` wrote: ``class``, ``state``, ``meta`` and the losses."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no tuned denoiser parameters at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unpickling failure means the same thing to the user
        raise ValueError(f"{path} is not a tuned-parameters file ({type(err).__name__})") from err
    if not isinstance(payload, dict) or "class" not in payload or "state" not in payload:
        raise ValueError(f"{path} is not a tuned-parameters file (written by python -m selfmodel.denoise.tune)")
    return upgrade_payload(payload)


def load_tuned(path: str | os.PathLike, denoiser: nn.Module) -> nn.Module:
    """Load parameters written by :func:`save_tuned` into ``denoiser`` (same class, same parameters); returns it.

    Raises FileNotFoundError for a missing file and ValueError for a file of another filter, or of the same
    filter with other :data:`STRUCTURAL_SETTINGS` (e.g. an NLM search window)."""
    payload = read_tuned(path)
    cls = _class_name(denoiser)
    if payload["class"] != cls:
        name = payload.get("meta", {}).get("denoise")
        what = f"denoise={name} ({payload['class']})" if name else payload["class"]
        raise ValueError(f"{path} holds parameters of {what}, not of {cls}")
    params = tunable_parameters(denoiser)
    if set(params) != set(payload["state"]):
        raise ValueError(
            f"{path} holds parameters {sorted(payload['state'])} of {cls}, this one has {sorted(params)} "
            "(e.g. a blind and a known-sigma Wiener differ)"
        )
    saved = payload.get("settings")  # absent in files written before it was recorded
    diff = nested_differences(saved, structural_settings(denoiser)) if saved is not None else {}
    if diff:
        listed = ", ".join(f"{k} {a} in the file, {b} here" for k, (a, b) in diff.items())
        raise ValueError(f"{path} was tuned with other filter settings ({listed}); re-tune, or set them back")
    with torch.no_grad():
        for n, p in params.items():
            v = payload["state"][n]
            if v.shape != p.shape:
                raise ValueError(f"{path}: parameter {n} has shape {tuple(v.shape)}, expected {tuple(p.shape)}")
            p.copy_(v)
    return denoiser
