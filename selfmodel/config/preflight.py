"""The command line of ``train.py`` / ``evaluate.py`` checked before Hydra runs it.

``@hydra.main`` composes the config before any of the project's code runs, so a mistake in the overrides
themselves (an option that does not exist, ``noise=pepper``; a key that is not in the config, ``noise.pp=0.1``
without ``+``; an override that does not parse) would reach the user as Hydra's multi-line report with exit
code 1. :func:`preflight` composes the same overrides first with Hydra's compose API and turns such a mistake
into the project's one line (:func:`selfmodel.base.commands.error_line`) and exit code 2.

A sweep (``-m noise=blur,sp``) is checked value by value: each swept value is composed once, with every other
sweep at its first value, so an unknown option anywhere in a sweep is found before any job starts. Command
lines with Hydra flags other than ``-m``/``--multirun`` (``--cfg``, ``--info``, ``-cn``, ...) are left to Hydra.

Example:
    >>> preflight("config", ["noise=sp", "noise.p=0.1"])  # doctest: +SKIP
    >>> preflight("config", ["noise=pepper"])  # doctest: +SKIP
    error: Could not find 'noise/pepper'; allowed: blur, gauss, none, random, sp
    (exits with status 2)
"""

from __future__ import annotations

import sys

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override, ValueType
from hydra.errors import HydraException
from omegaconf import OmegaConf

from selfmodel.base.commands import compose_command, error_line, unreadable_override
from selfmodel.base.locations import FolderError, check_writable_folder

MULTIRUN_FLAGS = ("-m", "--multirun")
ENUMERABLE_SWEEPS = (ValueType.CHOICE_SWEEP, ValueType.SIMPLE_CHOICE_SWEEP, ValueType.RANGE_SWEEP)


def _text(override: Override, value: str) -> str:
    """The override as a single (non-sweep) command-line word with ``value``."""
    prefix = {"ADD": "+", "FORCE_ADD": "++", "DEL": "~"}.get(override.type.name, "")
    package = f"@{override.package}" if override.package else ""
    return f"{prefix}{override.key_or_group}{package}={value}"


def single_runs(overrides: list[str]) -> list[list[str]]:
    """The non-sweep override lists that together try every swept value once (one list when nothing sweeps).

    Raises:
        ValueError: an override that does not parse (named).
    """
    parser = OverridesParser.create()
    parsed = []
    for word in overrides:
        try:
            parsed.extend(parser.parse_overrides([word]))
        except HydraException as err:
            reason = (str(err).strip().splitlines() or [type(err).__name__])[0]
            raise ValueError(unreadable_override(word, reason)) from None
    choices: list[list[str]] = []
    for word, o in zip(overrides, parsed, strict=True):
        if o.is_sweep_override() and o.value_type in ENUMERABLE_SWEEPS:
            choices.append([_text(o, v) for v in o.sweep_string_iterator()])
        elif o.is_sweep_override():  # interval / glob sweeps: their own sweeper resolves them
            choices.append([])
        else:
            choices.append([word])
    first = [c[0] for c in choices if c]
    runs = [first]
    for i, options in enumerate(choices):
        for value in options[1:]:
            run = [c[0] if j != i else value for j, c in enumerate(choices) if c]
            runs.append(run)
    return runs


def check_overrides(config_name: str, argv: list[str]) -> str | None:
    """One line saying what is wrong with the command line ``argv``, or None when Hydra can compose it."""
    if any(a.startswith("-") and a not in MULTIRUN_FLAGS for a in argv):
        return None
    overrides = [a for a in argv if a not in MULTIRUN_FLAGS]
    try:
        runs = single_runs(overrides)
        for run in runs:
            compose_command(config_name, run)
        return output_folder_problem(config_name, runs[0], multirun=any(a in MULTIRUN_FLAGS for a in argv))
    except HydraException as err:
        return error_line(err)
    except Exception as err:  # noqa: BLE001 - a user's mistake inside composition (interpolation, ...) or a bug
        line = error_line(err)
        if line is None:
            raise
        return line


def output_folder_problem(config_name: str, overrides: list[str], multirun: bool) -> str | None:
    """One line when the folder Hydra would write first (``hydra.run.dir``; ``hydra.sweep.dir`` for a sweep)
    cannot be a writable folder, else None."""
    cfg, _ = compose_command(config_name, overrides, keep_hydra=True)
    key = "hydra.sweep.dir" if multirun else "hydra.run.dir"
    folder = OmegaConf.select(cfg, key)
    if folder is None:
        return None
    try:
        check_writable_folder(key, str(folder))
    except FolderError as err:
        return str(err)
    return None


def preflight(config_name: str, argv: list[str] | None = None) -> None:
    """Exit with status 2 and one line on stderr when the overrides cannot be composed; return otherwise."""
    line = check_overrides(config_name, list(sys.argv[1:] if argv is None else argv))
    if line is not None:
        print(f"error: {line}", file=sys.stderr)
        raise SystemExit(2)
