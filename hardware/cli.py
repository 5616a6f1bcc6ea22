"""How every hardware command starts and fails: a Hydra config from ``conf/hardware/``, one-line errors.

``python -m hardware.<command> key=value ...`` composes ``conf/hardware/<command>.yaml`` (which pulls in the
arm, camera and recording settings of ``xl330.yaml``) with Hydra's override grammar, the same as
``train.py``: ``arm.port=/dev/ttyUSB1``, ``+new.key=1``, ``~key``. ``--sim`` is short for ``source=sim``;
``--help`` prints the command's docstring and its resolved config, ``--cfg`` only the config. Hydra's compose
API is used instead of ``@hydra.main`` so that a command writes no output folder or log file next to a
recording.

A user or hardware error (a bad value, a missing serial port or camera, a silent or dead servo, a lost port, a
servo fault, a joint that would not settle or follow) ends the command with one line on stderr, ``error:
...``, and exit code 2, no traceback; torque-off was tried on every servo by then, and the line names any servo
it did not reach. A bug still shows its traceback.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from hardware.servo import BusError
from selfmodel.base.commands import error_line

CONF_DIR = Path(__file__).resolve().parents[1] / "conf" / "hardware"
ALIASES = {"--sim": "source=sim"}


class StoppedError(RuntimeError):
    """A command stopped on purpose, e.g. a recording at a servo fault; the message says why, what next, and
    what torque-off did (``torque_reported``)."""

    torque_reported = False


HARDWARE_ERRORS = (BusError, StoppedError, ConnectionError, TimeoutError, EOFError, OSError)


def one_line(err: BaseException) -> str:
    """``err``'s message on one line (OmegaConf's and Hydra's multi-line messages folded, key named)."""
    lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
    keep = [ln for ln in lines if not ln.startswith(("full_key:", "object_type=", "reference_type="))]
    text = "; ".join(keep) or type(err).__name__
    key = getattr(err, "full_key", None)
    if isinstance(err, OmegaConfBaseException) and key and key not in text:
        text = f"{key}: {text}"
    return text


def compose_config(config_name: str, argv: Sequence[str]) -> DictConfig:
    """The resolved config of ``conf/hardware/<config_name>.yaml`` with ``argv`` as Hydra overrides."""
    overrides = [ALIASES.get(a, a) for a in argv]
    flags = [a for a in overrides if a.startswith("-")]
    if flags:
        raise ValueError(f"unknown option {flags[0]}; options: --sim, --help, --cfg; settings are key=value")
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3", job_name=config_name):
        cfg = compose(config_name=config_name, overrides=overrides)
    OmegaConf.resolve(cfg)
    return cfg


def as_dict(node: Any) -> Any:
    """A config node as plain Python containers."""
    return OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node


def run_command(
    config_name: str, fn: Callable[[DictConfig], Any], doc: str | None, argv: Sequence[str] | None = None
) -> Any:
    """Compose the config, run ``fn(cfg)``; a user or hardware error: one line on stderr and exit code 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if "--help" in argv or "-h" in argv or "--cfg" in argv:
            rest = [a for a in argv if a not in ("--help", "-h", "--cfg")]
            cfg = compose_config(config_name, rest)
            if "--cfg" not in argv:
                print((doc or "").strip() + "\n\nSettings (override any with key=value):\n")
            print(OmegaConf.to_yaml(cfg))
            return None
        cfg = compose_config(config_name, argv)
        return fn(cfg)
    except KeyboardInterrupt:
        print("interrupted (torque is off); run the same command again to resume a recording", file=sys.stderr)
        sys.exit(130)
    except Exception as err:  # noqa: BLE001 - sorted into user/hardware errors and bugs below
        if isinstance(err, (BusError, StoppedError)):  # its own message, not one of the errors it was raised from
            line = one_line(err)
        else:
            line = error_line(err)  # the project's one error style (selfmodel.base.commands) for Hydra and user errors
        if line is None and isinstance(err, HARDWARE_ERRORS):
            line = one_line(err)
        if line is None:
            raise
        print(f"error: {line}", file=sys.stderr)
        sys.exit(2)
