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
