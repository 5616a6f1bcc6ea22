"""Which exceptions are the user's mistakes or the machine's state (a bad value, a missing file, a folder that
cannot be written, a full disk), how to find one inside Hydra's wrappers, and the one line each is told with.

Every command turns such an error into one line on stderr and exit code 2 (:func:`user_message`); anything else
is a bug and keeps its traceback. :class:`TrainingInterrupted` is a run stopped by a signal (exit code 128 + its
number), here so that the entry points can tell it without importing the training side. A file or folder error
(any ``OSError`` with an error number) is told the same
way wherever it happens: ``cannot write PATH: <what the system said, in words>; <what to do>`` (``cannot use``
where it is not known to be a write); the writers of the project attach the file's path where the system gives
none (a full disk during ``write``). A leaf module (no
project imports), so every layer, hardware included, may use it.

Example:
    >>> import errno
    >>> user_message(OSError(errno.ENOSPC, "No space left on device", "/data/renders.npz"))  # doctest: +ELLIPSIS
    'cannot use /data/renders.npz: no space left on the device (...); free space there or write elsewhere'
"""

from __future__ import annotations

import errno
import os
import shutil
import signal
from pathlib import Path

from omegaconf.errors import OmegaConfBaseException

# a bad value, a missing file, a folder that cannot be written, a full disk, a path of the wrong kind
USER_ERRORS = (ValueError, OSError, OmegaConfBaseException)

#: errno -> (the words, what to do)
OS_ERRORS: dict[int, tuple[str, str]] = {
    errno.EACCES: ("permission denied", "make it writable or choose another folder"),
    errno.EPERM: ("operation not permitted", "make it writable or choose another folder"),
    errno.EROFS: ("read-only file system", "choose a folder on a writable disk"),
    errno.ENOSPC: ("no space left on the device", "free space there or write elsewhere"),
    errno.EDQUOT: ("disk quota exceeded", "free space there or write elsewhere"),
    errno.EFBIG: ("file too large for this file system or limit", "write elsewhere or lower the sizes"),
    errno.EISDIR: ("it is a folder, not a file", "remove or rename it"),
    errno.ENOTDIR: ("a part of the path is a file, not a folder", "choose another path"),
    errno.ENOENT: ("no such file or folder", "check the path"),
    errno.EEXIST: ("it exists already", "remove it or choose another path"),
    errno.ENAMETOOLONG: ("the name is too long", "choose a shorter path"),
    errno.EIO: ("input/output error (the disk or the network file system failed)", "check the disk"),
    errno.EMFILE: ("too many open files", "raise the limit (ulimit -n) or lower data.num_workers"),
    errno.ENOLCK: ("no locks available on this file system", "choose a folder on another file system"),
}


def user_error(err: BaseException) -> BaseException | None:
    """The user-facing error behind ``err``: Hydra wraps a constructor's ValueError in an
    InstantiationException; unwrap it so the message names the value, not the call site."""
    seen = err
    while seen is not None:
        if isinstance(seen, USER_ERRORS) and type(seen).__module__.split(".")[0] != "hydra":
            return seen
        seen = seen.__cause__ or seen.__context__
    return None


def _free_space(path: str) -> str:
    probe = path
    while probe and not os.path.exists(probe):
        probe = os.path.dirname(probe.rstrip("/")) or "/"
    try:
        free = shutil.disk_usage(probe or "/").free
    except OSError:
        return "free space unknown"
    for unit in ("bytes", "KB", "MB", "GB"):
        if free < 1024 or unit == "GB":
            return f"{free:.0f} {unit} free" if unit == "bytes" else f"{free:.1f} {unit} free"
        free /= 1024
    return ""


def describe_os_error(err: OSError, verb: str = "use") -> str:
    """One line for a file or folder error: ``cannot <verb> PATH: <words>; <what to do>``."""
    words, fix = OS_ERRORS.get(err.errno or -1, ((err.strerror or str(err)).lower(), "check the path"))
    if err.errno in (errno.ENOSPC, errno.EDQUOT) and err.filename is not None:
        words += f" ({_free_space(str(err.filename))})"
    where = err.filename if err.filename is not None else "a file (the system did not say which)"
    if err.filename2 is not None:
        where = f"{where} as {err.filename2}"
    return f"cannot {verb} {where}: {words}; {fix}"


def user_message(err: BaseException) -> str:
    """The one line a user reads for a user error ``err`` (see :func:`user_error`)."""
    if isinstance(err, OSError) and err.errno is not None and err.strerror is not None:
        return describe_os_error(err, getattr(err, "verb", "use"))
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


class TrainingInterrupted(Exception):  # noqa: N818 - what happened, not a programming error
    """A run stopped by a signal before it finished: during the fit at ``step`` (its checkpoint written, see
    :mod:`selfmodel.training.interrupt`), or outside it (``step`` None: rendering, scoring)."""

    def __init__(self, signum: int, step: int | None, max_steps: int | None, checkpoint: Path | None) -> None:
        self.signum, self.step, self.max_steps, self.checkpoint = signal.Signals(signum), step, max_steps, checkpoint
        if step is None:
            said = f"the run was stopped by {self.signum.name} before it finished"
        else:
            of = f" of {max_steps}" if max_steps is not None and max_steps > 0 else ""
            kept = (f"the checkpoint of step {step} is {checkpoint}" if checkpoint is not None
                    else "no checkpoint of it could be written")
            said = f"training stopped by {self.signum.name} at step {step}{of}, before it finished: {kept}"
        super().__init__(f"{said}; no metrics.json was written; run the same command again to resume")

    @property
    def exit_code(self) -> int:
        """128 + the signal's number, as a shell reports a process ended by that signal."""
        return 128 + int(self.signum)
