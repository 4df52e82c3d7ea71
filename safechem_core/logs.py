"""The SDK's loggers (``safechem.*``) and the level a command line asks for.

The library logs (envelope clamps, hand-overs, faults) and never installs handlers; the CLI's
``-q`` / ``-v`` set the level of the ``safechem`` logger and export it as
``SAFECHEM_LOG_LEVEL``, which every process that imports `safechem_core` applies, so worker
processes of the pipeline log at the level of the command that started them.
"""

from __future__ import annotations

import logging
import os

LOGGER = "safechem"
LEVEL_ENV = "SAFECHEM_LOG_LEVEL"
LEVEL_NAMES = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")
#: how a command's records read on stderr, in its process and in its worker processes
LOG_FORMAT = "%(levelname)s %(name)s: %(message)s"


def apply_level_from_env(environ: os._Environ[str] | dict[str, str] = os.environ) -> None:
    """Set the ``safechem`` logger's level from ``SAFECHEM_LOG_LEVEL`` when it is set."""
    name = environ.get(LEVEL_ENV, "").strip().upper()
    if not name:
        return
    logger = logging.getLogger(LOGGER)
    if name not in LEVEL_NAMES:
        logger.warning(
            "%s=%r is not a log level; ignored. Fix: one of %s",
            LEVEL_ENV,
            environ[LEVEL_ENV],
            ", ".join(LEVEL_NAMES),
        )
        return
    logger.setLevel(name)


def command_handler() -> logging.Handler:
    """A handler writing to the current stderr as a command does (`LOG_FORMAT`)."""
    handler = logging.StreamHandler()
    handler.setFormatter(logging.Formatter(LOG_FORMAT))
    return handler


def follow_command_in_worker(environ: os._Environ[str] | dict[str, str] = os.environ) -> None:
    """In a worker process a command started (``SAFECHEM_LOG_LEVEL`` set): its records read as
    the command's own (`command_handler`), not as bare messages. Without the variable (a
    library user's own pool) nothing is installed: the library never adds handlers there."""
    if not environ.get(LEVEL_ENV, "").strip():
        return
    logger = logging.getLogger(LOGGER)
    if not logger.handlers:
        logger.addHandler(command_handler())
        logger.propagate = False
