"""The project's checkpoints: what they carry besides the weights, how they are read back, and whether one fits
the network the config builds.

Every checkpoint written by ``train.py`` holds, under :data:`CHECKPOINT_KEY`, the model kind and the run's
resolved config (written by :class:`selfmodel.training.callbacks.ConfigInCheckpoint`), so a checkpoint rebuilds itself.
A checkpoint whose network does not fit the one configured is refused with one line naming the override that
matches it, instead of the framework's list of tensor size mismatches; one whose weights are not finite is
refused too. A leaf module (only the finite guards, another leaf, below it).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path

import torch
from torch import nn

from selfmodel.base.finite import check_finite_state

# The entry of every checkpoint that holds {"kind": model kind, "config": the run's resolved config}.
CHECKPOINT_KEY = "selfmodel"


def load_checkpoint(path: str | Path, kind: str) -> dict:
    """Load a checkpoint and check that it was written for ``kind``; one clear error otherwise."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # noqa: BLE001 - any unpickling failure means the same thing to the user
        raise ValueError(f"checkpoint {path} cannot be read ({type(err).__name__}: {err})") from err
    meta = ckpt.get(CHECKPOINT_KEY) if isinstance(ckpt, dict) else None
    if meta is None:
        raise ValueError(f"checkpoint {path} was not written by this project (no '{CHECKPOINT_KEY}' entry)")
    if meta["kind"] != kind:
        raise ValueError(f"checkpoint {path} holds a '{meta['kind']}' model, but model={kind} was asked for")
    check_finite_state(ckpt.get("state_dict", {}), f"checkpoint {path}")  # no NaN model is scored
    return ckpt


def checkpoint_config(ckpt: dict) -> dict:
    """The resolved config of the run that wrote ``ckpt`` (a checkpoint from :func:`load_checkpoint`)."""
    return ckpt[CHECKPOINT_KEY]["config"]


def _flat(values: Mapping, prefix: str = "") -> dict:
    """Nested settings as dotted keys (``field.width``), the form a command-line override takes; an empty key
    (a module's own settings, named "" by ``named_modules``) adds no part."""
    out = {}
    for k, v in values.items():
        key = f"{prefix}{k}" if k != "" else prefix.rstrip(".")
        if isinstance(v, Mapping):
            out.update(_flat(v, f"{key}." if key else ""))
        else:
            out[key] = v
    return out


def nested_differences(saved: Mapping, current: Mapping) -> dict[str, tuple]:
    """{dotted key: (saved value, current value)} for every setting that differs (None where one side lacks it),
    sorted by key. Used for checkpoints here and for tuned-denoiser files (``selfmodel.denoise.tune``)."""
    a, b = _flat(saved), _flat(current)
    return {k: (a.get(k), b.get(k)) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)}


def hparam_mismatch_message(path, saved: dict, configured: dict, keys: Iterable[str]) -> str | None:
    """One line naming each setting under ``keys`` whose checkpoint value differs from the config's, with the
    override that matches the checkpoint; None when they all agree."""
    keys = list(keys)
    diff = nested_differences({k: saved.get(k) for k in keys}, {k: configured.get(k) for k in keys})
    if not diff:
        return None
    said = ", ".join(f"model.module.{k}={a} in the checkpoint, {b} in the config" for k, (a, b) in diff.items())
    fix = " ".join(f"model.module.{k}={a}" for k, (a, _) in diff.items())
    return f"checkpoint {path} has another network ({said}): add {fix}"


def check_resumable(module: nn.Module, ckpt: dict, path) -> None:
    """Refuse, in one line, a checkpoint whose weights do not fit ``module`` (another width, depth, ...)."""
    ours = module.state_dict()
    theirs = ckpt.get("state_dict", {})
    # an empty buffer is a placeholder whose size is known only once filled (the self-model's static pixels,
    # selfmodel.ffksm.static), so it takes whatever size the checkpoint holds
    fits = set(ours) == set(theirs) and all(ours[k].shape == theirs[k].shape or ours[k].numel() == 0 for k in ours)
    if fits:
        return
    hp = dict(ckpt.get("hyper_parameters", {}))
    # the settings that shape the network where the module names them (the segmenter does), else all of them
    keys = list(module.net_config()) if hasattr(module, "net_config") else sorted(set(hp) & set(module.hparams))
    message = hparam_mismatch_message(path, hp, dict(module.hparams), keys)
    raise ValueError(message or f"checkpoint {path} holds weights of another network than model.module builds")
