"""How every ``python -m`` command of the project reads its arguments and reports a user's mistake.

One way to override: the command line is a list of Hydra overrides (``key=value``, ``+key=value``, ``~key``,
``group=option``), composed onto the command's own config in ``conf/``, exactly as for ``train.py``. One error
style: a bad override or value is one line on stderr and exit code 2, never a traceback; anything else is a bug
and keeps its traceback.

A leaf module (the user errors aside, no project imports), so a command anywhere in the layers may use it.

Example:
    >>> def hello(cfg, choices):
    ...     print(f"hello {cfg.name}")
    ...     return 0
    >>> run_command("my_command", hello, ["name=arm"], usage="python -m my.command name=NAME")  # doctest: +SKIP
"""

from __future__ import annotations

import shlex
import string
import sys
from collections.abc import Callable
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import HydraException, MissingConfigException, OverrideParseException
from omegaconf import DictConfig, open_dict

from selfmodel.base.errors import user_error, user_message

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"


def _first_line(err: BaseException) -> str:
    return (str(err).strip().splitlines() or [type(err).__name__])[0].strip()


#: what Hydra's grammar reads in a value that is not quoted (its lexer's ID and UNQUOTED_CHAR, and blanks)
UNQUOTED_VALUE_CHARS = frozenset(string.ascii_letters + string.digits + "_-/\\+.$%*@?| \t")
#: characters that give a value structure (lists, sweeps, functions, dicts, interpolations) when not quoted
STRUCTURE_CHARS = frozenset("[]{}(),:=")


def unreadable_override(word: str, reason: str) -> str:
    """The line for an override ``word`` that Hydra's grammar could not read (``reason``: its parser's words).

    For ``key=value`` it names the first character Hydra never reads in an unquoted value (non-ASCII letters,
    ``~``, ``#``, ``&``, a quote, ...) and gives the word with its value quoted, ready to paste into a shell
    (Hydra reads a quoted value as plain text).

    Example:
        >>> line = unreadable_override("background.dir=/tmp/фото", "LexerNoViableAltException")
        >>> print(line.split("quote the value: ")[1].split(" (")[0])
        'background.dir="/tmp/фото"'
    """
    key, sep, value = word.partition("=")
    if not sep or not key or value[:1] in ("'", '"'):
        return (f"cannot read the override {word!r} ({reason}); arguments are key=value overrides, as for "
                "train.py")
    bad = next((c for c in value if c not in UNQUOTED_VALUE_CHARS and c not in STRUCTURE_CHARS), None)
    if bad is None:
        bad = next((c for c in value if c in STRUCTURE_CHARS), None)
        why = (f"{bad!r} gives a value structure (a list, a sweep, a function)" if bad is not None
               else f"the value does not parse ({reason})")
    else:
        why = f"Hydra reads a value that is not quoted as ASCII letters, digits and _-/+.$%*@?| only, not {bad!r}"
    hydra_word = f'{key}="{value}"' if '"' not in value else f"{key}='{value}'"
    return (f"cannot read the override {word!r}: {why}; if it is a path or text, quote the value: "
            f"{shlex.quote(hydra_word)} (the outer quotes are for the shell, the inner ones for Hydra)")


def error_line(err: BaseException) -> str | None:
    """The one line a user reads for ``err``, or None when ``err`` is not a user's mistake (a bug)."""
    if isinstance(err, MissingConfigException):
        text = str(err)
        head = _first_line(err).split(": ", 1)[-1]  # "Could not find 'task/walk'"
        listed = text.split("Available options in", 1)[1].split("Config search path")[0] if "Available" in text else ""
        options = [o.strip() for o in listed.splitlines()[1:] if o.strip()]
        return f"{head}; allowed: {', '.join(options)}" if options else head
    if isinstance(err, OverrideParseException):
        lines = [line.strip() for line in str(err).splitlines() if line.strip() and "hydra.cc" not in line]
        if getattr(err, "override", None):
            return unreadable_override(str(err.override), lines[-1] if lines else type(err).__name__)
        return ": ".join(lines) + " (arguments are key=value overrides, as for train.py)"
    if isinstance(err, HydraException):
        cause = err.__cause__ or err.__context__
        lines = [line.strip() for line in str(err).splitlines() if line.strip()]
        said = lines[0] + (f" {_first_line(cause)}" if cause is not None else "")
        return said + (f"; {lines[1][0].lower()}{lines[1][1:]}" if len(lines) > 1 else "")
    cause = user_error(err)
    return user_message(cause) if cause is not None else None


def compose_command(config_name: str, argv: list[str], keep_hydra: bool = False) -> tuple[DictConfig, dict]:
    """``conf/<config_name>.yaml`` with the overrides ``argv``; returns (config, the groups' chosen options).
    ``keep_hydra``: the config keeps its ``hydra`` node (the run and sweep folders, ...)."""
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name=config_name, overrides=list(argv), return_hydra_config=True)
    choices = dict(cfg.hydra.runtime.choices)
    if not keep_hydra:
        with open_dict(cfg):
            del cfg["hydra"]
    return cfg, choices


def positive_option(cfg: DictConfig, key: str, kind: type) -> int | float:
    """A command's own option ``cfg[key]`` as ``kind`` (int or float), > 0, or a one-line ValueError naming it."""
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


def run_command(config_name: str, run: Callable[[DictConfig, dict], int], argv: list[str] | None = None,
                usage: str = "") -> int:
    """Compose ``conf/<config_name>.yaml`` with ``argv`` (default: ``sys.argv[1:]``) and return
    ``run(cfg, choices)``; ``-h``/``--help`` prints ``usage``; a user's mistake prints one line and returns 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help") for a in argv):
        print(usage)
        return 0
    try:
        cfg, choices = compose_command(config_name, argv)
        return run(cfg, choices)
    except Exception as err:  # noqa: BLE001 - user errors become one line, the rest propagates
        line = error_line(err)
        if line is None:
            raise
        print(f"error: {line}", file=sys.stderr)
        return 2
