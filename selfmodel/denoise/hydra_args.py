"""Arguments of the denoise commands (``tune``, ``iftsvm.fit``) parsed by Hydra, with the project's error style.

Both commands are ``python -m ...`` modules with key=value arguments, each a Hydra override of one primary
config in ``conf/`` (``tune.yaml``, ``fit.yaml``): one way to override, as ``train.py``. They compose with
Hydra's API rather than ``@hydra.main`` so that a bad argument, like any other user error, is one line on
stderr and exit status 2 (:func:`run_command`), not a traceback or Hydra's multi-line report.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf, open_dict

from selfmodel.errors import user_error

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"


def compose_args(config_name: str, argv: list[str]) -> tuple[DictConfig, dict[str, str]]:
    """The config ``conf/<config_name>.yaml`` with the overrides ``argv``, and its group choices.

    Raises ValueError with the first line of Hydra's message (which names the key or option) for a bad one."""
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name=config_name, overrides=list(argv), return_hydra_config=True)
    except HydraException as err:
        first = str(err).strip().splitlines()[0]
        raise ValueError(f"bad override: {first}") from None
    finally:
        GlobalHydra.instance().clear()
    choices = {k: str(v) for k, v in OmegaConf.to_container(cfg.hydra.runtime.choices).items() if v is not None}
    with open_dict(cfg):
        del cfg["hydra"]
    return cfg, choices


def positive(cfg: DictConfig, key: str, kind: type) -> int | float:
    """``cfg[key]`` as ``kind`` (int or float), > 0, or a one-line ValueError naming the key."""
    value = cfg.get(key)
    try:
        v = kind(value)
        if kind is int and v != float(value):
            raise ValueError
    except (TypeError, ValueError):
        raise ValueError(f"{key} must be {'an integer' if kind is int else 'a number'}, got {value!r}") from None
    if not v > 0:
        raise ValueError(f"{key} must be > 0, got {value}")
    return v


def run_command(body: Callable[[list[str]], object], argv: list[str] | None, doc: str) -> int:
    """Run ``body(argv)``: 0 on success; a user error prints ``error: <one line>`` and returns 2; bugs raise.

    ``-h``/``--help`` (or no argument, when ``doc`` says one is needed) prints ``doc``."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in ("-h", "--help"):
        print(doc)
        return 0
    try:
        body(argv)
    except Exception as err:  # noqa: BLE001 - user errors become one line, the rest propagates
        cause = user_error(err)
        if cause is None:
            raise
        print(f"error: {cause}", file=sys.stderr)
        return 2
    return 0
