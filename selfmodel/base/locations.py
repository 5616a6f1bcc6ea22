"""Where the project writes: a location as the user gave it, resolved once (``~`` and ``$VAR`` expanded, relative
to the launch folder, normalised), and a folder checked before any work.

The render cache's root comes from ``SELFMODEL_CACHE`` when it is set and not blank, else from the default that
conf/config.yaml passes (``<launch folder>/.cache``): ``paths.cache_dir: ${selfmodel_cache:...}``, a resolver
registered when this module is imported (``selfmodel/__init__.py`` imports it, so composing the config with
Hydra's compose API works too). An empty ``SELFMODEL_CACHE`` is unset (it is not the root folder), and
``SELFMODEL_CACHE='~/x'`` is the home folder's ``x`` (not a folder named ``~``).

:func:`check_writable_folder` is the one check of a folder the run will write: it must be a folder (or not
exist yet, below a folder) that this process may write, on a file system that is not read-only.

Example:
    >>> import os
    >>> str(expand_location("/data/../cache"))
    '/cache'
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

from omegaconf import OmegaConf

CACHE_ENV = "SELFMODEL_CACHE"


def expand_location(value: str | os.PathLike, base: str | os.PathLike | None = None) -> Path:
    """``value`` with ``~`` and ``$VAR`` expanded, made absolute against ``base`` (default: the current folder)
    and normalised (``a/../b`` is ``b``; symbolic links are kept)."""
    text = os.path.expandvars(os.path.expanduser(str(value).strip()))
    path = Path(text)
    if not path.is_absolute():
        path = Path(base if base is not None else os.getcwd()) / path
    return Path(os.path.normpath(path))


def cache_root(default: str | os.PathLike) -> str:
    """The render cache's root: ``$SELFMODEL_CACHE`` when set and not blank, else ``default``; expanded."""
    chosen = os.environ.get(CACHE_ENV, "").strip() or str(default)
    return str(expand_location(chosen))


if not OmegaConf.has_resolver("selfmodel_cache"):
    OmegaConf.register_new_resolver("selfmodel_cache", cache_root)


def cache_source(path: str | os.PathLike) -> str:
    """`` (from SELFMODEL_CACHE)`` when ``path`` lies in the folder that variable names, else ``""``: the words
    that tell a user where a bad cache location came from."""
    env = os.environ.get(CACHE_ENV, "").strip()
    if not env:
        return ""
    root = expand_location(env)
    path = Path(path)
    return f" (from {CACHE_ENV})" if path == root or root in path.parents else ""


class FolderError(ValueError):
    """A folder the run would write that is not a writable folder (the message names it and the key)."""


def check_writable_folder(key: str, path: str | os.PathLike, source: str = "") -> Path:
    """``path`` (expanded) when it is a folder this process may write, or does not exist yet below one.

    Raises:
        FolderError: one line ``key: PATH<source> is a file, not a folder`` (or: cannot be written, on a
        read-only file system, ...), naming what to change.
    """
    path = expand_location(path)
    probe = path
    while not probe.exists():
        if probe.is_symlink():
            raise FolderError(f"{key}: {_named(path, probe, source)} is a link to nothing; choose another folder")
        probe = probe.parent
    if not probe.is_dir():
        raise FolderError(f"{key}: {_named(path, probe, source)} is a file, not a folder; choose a folder "
                          f"({key}=DIR)")
    if not os.access(probe, os.W_OK | os.X_OK):
        if _read_only(probe):
            why, fix = "is on a read-only file system", "choose a folder on a writable disk"
        else:
            why, fix = "cannot be written (permission denied)", "make it writable or choose another folder"
        raise FolderError(f"{key}: {_named(path, probe, source)} {why}; {fix} ({key}=DIR)")
    return path


def _named(path: Path, probe: Path, source: str) -> str:
    """``PATH<source>``, or ``PATH<source>: its folder PROBE`` when the fault is in a folder above it."""
    return f"{path}{source}" if probe == path else f"{path}{source}: {probe}"


def _read_only(folder: Path) -> bool:
    try:
        return bool(os.statvfs(folder).f_flag & os.ST_RDONLY)
    except OSError as err:
        return err.errno == errno.EROFS
