"""The project's checkpoints: what they carry besides the weights, how they are read back, and whether one fits
the network the config builds.

Every checkpoint written by ``train.py`` holds, under :data:`CHECKPOINT_KEY`, the model kind, the run's
resolved config and the fingerprint of the data it was trained on (the robot, its joints and their limits, the
damage variant, the camera, the kind of data: ``FrameDataModule.fingerprint``), written by
:class:`selfmodel.training.callbacks.ConfigInCheckpoint`, so a checkpoint rebuilds itself and knows what it is a
model of. :func:`check_same_data` refuses, in one line naming ``ckpt_path`` and what differs, to score or resume a
model of one robot on the data of another.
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


#: the config keys of the data that say the same as a fingerprint entry (the comparison of a checkpoint written
#: without a fingerprint), and the overrides that give the checkpoint's own data back
DATA_KEYS = {"data": "_target_", "robot": "robot", "joints": "joints", "variant": "variant", "camera": "camera",
             "resolution": "resolution"}


def _said(entry: str, a, b) -> str:
    if entry == "robot_file":
        return ""
    if entry == "joints" and isinstance(a, list) and isinstance(b, list):
        return f"joints: {len(a)} in the checkpoint ({', '.join(a)}), {len(b)} here ({', '.join(b)})"
    if entry == "camera" and isinstance(a, dict) and isinstance(b, dict):
        size_a, size_b = (a.get("width"), a.get("height")), (b.get("width"), b.get("height"))
        if size_a != size_b and _same_camera(_scaled(a, size_b), b):
            return f"camera: {size_a[0]}x{size_a[1]} px in the checkpoint, {size_b[0]}x{size_b[1]} here"
        keys = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
        return "camera: " + ", ".join(f"{k} {a.get(k)} in the checkpoint, {b.get(k)} here" for k in keys)
    return f"{entry.replace('_', ' ')}: {a} in the checkpoint, {b} here"


def _scaled(camera: dict, size: tuple) -> dict:
    """``camera`` (a fingerprint's) with its image scaled to ``size``: the same camera at another resolution."""
    sx, sy = size[0] / camera["width"], size[1] / camera["height"]
    out = dict(camera, width=size[0], height=size[1])
    for key, scale in (("fx", sx), ("cx", sx), ("fy", sy), ("cy", sy)):
        out[key] = camera[key] * scale
    return out


def _same_camera(a: dict, b: dict, tol: float = 1e-5) -> bool:
    """Two cameras (fingerprints) equal up to the rounding of their numbers."""
    def close(x, y) -> bool:
        if isinstance(x, list) and isinstance(y, list):
            return len(x) == len(y) and all(close(u, v) for u, v in zip(x, y, strict=True))
        if isinstance(x, (int, float)) and isinstance(y, (int, float)):
            return abs(x - y) <= tol * max(1.0, abs(x), abs(y))
        return x == y
    return set(a) == set(b) and all(close(a[k], b[k]) for k in a)


def _value(v) -> str:
    """A value as a command-line override writes it (None: null)."""
    return "null" if v is None else str(v).replace(" ", "")


def _fix(entry: str, saved_data: Mapping, a, b) -> str:
    """The override that gives the data the checkpoint was trained on back, for a differing ``entry``."""
    if entry == "data":
        return f"data={a}"
    if entry in ("robot", "joints", "joint_limits"):  # the robot file (and its joints) of the checkpoint
        joints = saved_data.get("joints")
        return f"data.robot={_value(saved_data.get('robot'))}" + (f" data.joints={_value(joints)}" if joints else "")
    if entry == "variant":
        return f"data.variant={a}"
    if entry == "camera" and isinstance(a, dict) and isinstance(b, dict) \
            and _same_camera(_scaled(a, (b["width"], b["height"])), b):
        return f"data.resolution={a['width']}"
    if entry in ("camera", "resolution"):
        return f"data.{entry}={_value(saved_data.get(entry))}"
    return ""


def data_differences(saved: Mapping, here: Mapping) -> dict[str, tuple]:
    """{entry: (checkpoint's, here)} of two data fingerprints (``robot_file`` only names the robot)."""
    return {k: (saved.get(k), here.get(k)) for k in sorted(set(saved) | set(here))
            if k != "robot_file" and saved.get(k) != here.get(k)}


def check_same_data(ckpt: dict, here: Mapping, here_config: Mapping, path, allow_variant: bool = False,
                    doing: str = "scored") -> None:
    """Refuse, in one ``ValueError`` line naming ``ckpt_path`` and every difference, a checkpoint whose data
    fingerprint is not ``here`` (the data the run would score or train on).

    Args:
        ckpt: a checkpoint from :func:`load_checkpoint`.
        here: the fingerprint of this run's data (``FrameDataModule.fingerprint``).
        here_config: this run's resolved ``data`` node (compared instead, for a checkpoint written without a
            fingerprint).
        allow_variant: a damage variant other than the checkpoint's is allowed (``ckpt_on_damaged=true``: the
            damage experiment scores an intact arm's model on its damaged variant); nothing else may differ.
        doing: what the run would have done (``scored``, ``trained``).
    """
    meta = ckpt[CHECKPOINT_KEY]
    saved_data = dict((meta.get("config") or {}).get("data") or {})
    saved = meta.get("fingerprint")
    if saved is None:  # a checkpoint written before fingerprints: its data config says as much as it can
        saved = {k: saved_data.get(v) for k, v in DATA_KEYS.items()}
        here = {k: here_config.get(v) for k, v in DATA_KEYS.items()}
    diff = data_differences(saved, here)
    if allow_variant:
        diff.pop("variant", None)
    if not diff:
        return
    if "robot" in diff:  # named by its file, and by its content where the names agree (an edited file)
        names = [fp.get("robot_file") or fp.get("robot") for fp in (saved, here)]
        if names[0] == names[1]:
            names = [f"{name} (content {fp.get('robot')})" for name, fp in zip(names, (saved, here), strict=True)]
        diff["robot"] = tuple(names)
    said = "; ".join(s for s in (_said(k, *v) for k, v in diff.items()) if s)
    fixes = " ".join(dict.fromkeys(f for f in (_fix(k, saved_data, *v) for k, v in diff.items()) if f))
    damaged = " (or ckpt_on_damaged=true to use it on a damaged variant on purpose)" if set(diff) == {"variant"} \
        else ""
    raise ValueError(f"ckpt_path={path} was trained on other data than this run's ({said}); nothing was {doing}: "
                     f"use it on the data it was trained on ({fixes}){damaged}")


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
    transient = tuple(getattr(module, "TRANSIENT_STATE", ()))  # saved, never restored (the module drops it)
    theirs = {k: v for k, v in ckpt.get("state_dict", {}).items() if not (transient and k.startswith(transient))}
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
