"""One writer per run folder: the lock a run holds on its folder while it works (``RUN/.run.lock``).

Why: without it two trainings started into one folder both run, interleaving their CSV rows and writing
``last.ckpt`` and ``last-v1.ckpt``. The lock is a file holding its holder's record (pid, host, start time,
command) and an exclusive ``flock`` on it, which the kernel releases when the holder ends however it ends
(``kill -9`` included). So:

- a second run into a folder whose lock is held is refused in one line naming the holder
  (:class:`FolderLockedError`), and writes nothing;
- a lock file left by a holder that is gone (its ``flock`` released: it was killed) is taken over, with one line
  naming the run that left it;
- a holder on another host, on a file system whose locks this host cannot see, refreshes the lock file's time
  every :data:`HEARTBEAT_S`; its record counts as held until it has not been refreshed for :data:`STALE_AFTER_S`.

The lock is released, and its file removed, when the run ends (returns, fails, or is stopped by a signal).
The processes of one multi-process training (DDP: Lightning starts ranks 1.. as copies of the command, each with
its rank in the environment) are one run: rank 0 holds the lock, the others write into the folder under it.

Example:
    >>> with folder_lock("/tmp/run", "train"):  # doctest: +SKIP
    ...     ...  # the run writes its folder
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import fcntl
import json
import os
import socket
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from selfmodel.base.atomic import named
from selfmodel.run.folder import FolderInUseError

LOCK_FILE = ".run.lock"
HEARTBEAT_S = 60.0
STALE_AFTER_S = 15 * 60.0  # a record of another host not refreshed for this long: its holder is gone


#: environment variables that say a process's rank in a multi-process training (Lightning, torchrun, SLURM)
RANK_VARIABLES = ("RANK", "LOCAL_RANK", "SLURM_PROCID")


def secondary_rank() -> bool:
    """Whether this process is a rank other than 0 of a multi-process training."""
    for name in RANK_VARIABLES:
        with contextlib.suppress(ValueError):
            if int(os.environ.get(name, "0")) != 0:
                return True
    return False


class FolderLockedError(FolderInUseError):
    """The run folder is being written by another run (the message names it)."""


def _record(command: str) -> dict:
    return {"pid": os.getpid(), "host": socket.gethostname(),
            "started": datetime.datetime.now().isoformat(timespec="seconds"),
            "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]) if sys.argv and sys.argv[0] else command}


def _read(fd: int) -> dict | None:
    os.lseek(fd, 0, os.SEEK_SET)
    data = b""
    while chunk := os.read(fd, 65536):
        data += chunk
    try:
        record = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def _holder(record: dict | None) -> str:
    if not record:
        return "a run whose record cannot be read"
    return (f"pid {record.get('pid')} on {record.get('host')}, since {record.get('started')}: "
            f"{record.get('command')}")


def _refused(out_dir: Path, record: dict | None) -> FolderLockedError:
    return FolderLockedError(f"{out_dir} is being written by another run ({_holder(record)}); nothing was written: "
                             "wait for it to finish, or run in another folder (hydra.run.dir=...)")


def _may_live_elsewhere(record: dict | None, path: Path) -> bool:
    """A record of another host refreshed recently: its holder may be running there."""
    if not record or record.get("host") == socket.gethostname():
        return False
    try:
        return time.time() - path.stat().st_mtime < STALE_AFTER_S
    except OSError:
        return False


def _acquire(out_dir: Path, command: str) -> int:
    path = out_dir / LOCK_FILE
    for _ in range(5):  # the file may be removed by its holder between our open and our lock: open it again
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            record = _read(fd)
            os.close(fd)
            raise _refused(out_dir, record) from None
        except OSError as err:
            os.close(fd)
            raise named(err, path) from err
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if not same:
            os.close(fd)
            continue
        previous = _read(fd)
        if _may_live_elsewhere(previous, path):
            os.close(fd)
            raise _refused(out_dir, previous)
        if previous:
            print(f"note: {path} was left by {_holder(previous)}, which ended without releasing it (killed?); "
                  "taken over")
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, (json.dumps(_record(command), sort_keys=True) + "\n").encode())
        os.fsync(fd)
        return fd
    raise _refused(out_dir, None)


def _heartbeat(path: Path, stop: threading.Event) -> None:
    while not stop.wait(HEARTBEAT_S):
        with contextlib.suppress(OSError):
            os.utime(path)


@contextlib.contextmanager
def folder_lock(out_dir: str | os.PathLike, command: str) -> Iterator[Path]:
    """Hold ``out_dir``'s lock (the folder is made if need be) for the ``with`` block; see the module docstring.

    Raises:
        FolderLockedError: another run holds it.
        OSError: the folder or its lock file cannot be made (named).
    """
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise named(err, out_dir) from err
    if secondary_rank():  # rank 0 of this training holds the lock
        yield out_dir / LOCK_FILE
        return
    fd = _acquire(out_dir, command)
    path = out_dir / LOCK_FILE
    stop = threading.Event()
    beat = threading.Thread(target=_heartbeat, args=(path, stop), daemon=True, name="run-folder-lock")
    beat.start()
    try:
        yield path
    finally:
        stop.set()
        with contextlib.suppress(OSError):
            if os.fstat(fd).st_ino == os.stat(path).st_ino:
                path.unlink()  # removed while still held: nobody takes over a file that is going away
        os.close(fd)


def lock_errno_unsupported(err: OSError) -> bool:
    """Whether ``err`` says the file system has no locks (a folder there cannot hold a run)."""
    return err.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL)
