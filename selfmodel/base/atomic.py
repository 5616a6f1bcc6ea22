"""Atomic file writes: a crash never leaves a half-written file in place of a good one, and a failed write names
the file it was writing (the system names none when a disk fills during ``write``): the ``OSError`` raised
carries ``filename`` = the destination, ``verb`` = ``"write"``, for :func:`selfmodel.base.errors.user_message`."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any


def named(err: OSError, path: str | os.PathLike, verb: str = "write") -> OSError:
    """``err`` as the same kind of error about ``path`` (what was being written when it happened)."""
    if err.errno is None:
        return err
    out = type(err)(err.errno, err.strerror or os.strerror(err.errno), str(path))
    out.verb = verb  # type: ignore[attr-defined]
    return out


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], None]) -> Path:
    """Call ``write(f)`` on a temporary file beside ``path``, fsync it, then rename it over ``path``.

    Raises:
        OSError: any failure of the file system, naming ``path`` (see the module docstring).
    """
    path = Path(path)
    try:
        return _atomic_write(path, write)
    except OSError as err:
        raise named(err, path) from err


def _atomic_write(path: Path, write: Callable[[IO[bytes]], None]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the mode a plain open() would
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    return atomic_write(path, lambda f: f.write(data))


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")
