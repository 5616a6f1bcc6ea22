"""Which exceptions are the user's mistakes (a bad value, a missing file), and how to find one inside Hydra's
wrappers.

Every command turns such an error into one line on stderr and exit code 2; anything else is a bug and keeps its
traceback. A leaf module (no project imports), so every layer, hardware included, may use it.
"""

from __future__ import annotations

from omegaconf.errors import OmegaConfBaseException

# a bad value, a missing file, a folder that cannot be written or a path of the wrong kind
USER_ERRORS = (ValueError, FileNotFoundError, PermissionError, NotADirectoryError, IsADirectoryError,
               OmegaConfBaseException)


def user_error(err: BaseException) -> BaseException | None:
    """The user-facing error behind ``err``: Hydra wraps a constructor's ValueError in an
    InstantiationException; unwrap it so the message names the value, not the call site."""
    seen = err
    while seen is not None:
        if isinstance(seen, USER_ERRORS) and type(seen).__module__.split(".")[0] != "hydra":
            return seen
        seen = seen.__cause__ or seen.__context__
    return None
