"""Whether a checkpoint's network fits the one the config builds: one clear line naming the override, instead
of the framework's list of tensor size mismatches."""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from torch import nn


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
    fits = set(ours) == set(theirs) and all(ours[k].shape == theirs[k].shape for k in ours)
    if fits:
        return
    hp = dict(ckpt.get("hyper_parameters", {}))
    # the settings that shape the network where the module names them (the segmenter does), else all of them
    keys = list(module.net_config()) if hasattr(module, "net_config") else sorted(set(hp) & set(module.hparams))
    message = hparam_mismatch_message(path, hp, dict(module.hparams), keys)
    raise ValueError(message or f"checkpoint {path} holds weights of another network than model.module builds")
