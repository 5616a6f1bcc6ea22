"""What a run prints: one line per event, and nothing from the libraries that is not about the run.

Lightning's loggers bring their own console handlers (``lightning`` always, ``lightning.pytorch`` when imported
before Hydra configures logging) and also pass their records on to Hydra's handlers: each line appeared twice
on the terminal, or not at all in the run's ``train.log``. :func:`configure_run_output` sends every record
through the root logger that Hydra set up (its console and its log file, once each), and drops what is
advertising or a library's own deprecation notice: Lightning's "Tip" lines, the ``_pytree`` deprecation warning
of Lightning's utilities, PyOpenGL's note about an optional accelerator, the ``weights_only`` default of
checkpoint saving.
"""

from __future__ import annotations

import logging
import warnings

LIBRARY_LOGGERS = ("lightning", "lightning.pytorch", "lightning.fabric")
QUIET_PREFIXES = ("💡 Tip:", "`weights_only` was not set")


class _DropNoise(logging.Filter):
    """Drops the records whose message starts with one of :data:`QUIET_PREFIXES`."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.getMessage()).startswith(QUIET_PREFIXES)


_FILTER = _DropNoise()


def configure_run_output() -> None:
    """One line per event through Hydra's handlers (see the module docstring); safe to call more than once."""
    for name in LIBRARY_LOGGERS:
        logger = logging.getLogger(name)
        for handler in list(logger.handlers):
            if type(handler) is logging.StreamHandler:
                logger.removeHandler(handler)
        logger.propagate = True
    for name in ("lightning.pytorch.utilities.rank_zero", "lightning.pytorch.trainer.connectors.checkpoint_connector",
                 "lightning.fabric.utilities.rank_zero"):
        if _FILTER not in logging.getLogger(name).filters:
            logging.getLogger(name).addFilter(_FILTER)
    logging.getLogger("OpenGL.acceleratesupport").setLevel(logging.WARNING)
    warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\)", category=Warning)
