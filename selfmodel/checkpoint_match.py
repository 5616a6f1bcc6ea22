"""Whether a checkpoint's network fits the one the config builds: one clear line naming the override, instead
of the framework's list of tensor size mismatches."""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from torch import nn


def _flat(values: dict, prefix: str = "") -> dict:
    """Nested hyper-parameters as dotted keys (``field.width``), the form a command-line override takes."""
    out = {}
    for k, v in values.items():
        if isinstance(v, Mapping):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def hparam_mismatch_message(path, saved: dict, configured: dict, keys: Iterable[str]) -> str | None:
    """One line naming each setting under ``keys`` whose checkpoint value differs from the config's, with the
    override that matches the checkpoint; None when they all agree."""
    keys = list(keys)
    saved = _flat({k: saved.get(k) for k in keys})
    configured = _flat({k: configured.get(k) for k in keys})
    diff = {k: (saved.get(k), configured.get(k)) for k in sorted(set(saved) | set(configured))}
    diff = {k: v for k, v in diff.items() if v[0] != v[1]}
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
