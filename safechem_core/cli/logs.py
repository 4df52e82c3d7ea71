"""``-q`` / ``-v``: how much the SDK logs while a command runs, in this process and its workers."""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from contextlib import contextmanager

from ..logs import LEVEL_ENV, LOGGER, command_handler


def level_for(quiet: int, verbose: int) -> int:
    """WARNING by default; each -q one step up (ERROR, CRITICAL), each -v one down (INFO, DEBUG)."""
    return min(logging.CRITICAL, max(logging.DEBUG, logging.WARNING + 10 * (quiet - verbose)))


@contextmanager
def command_logging(level: int) -> Iterator[None]:
    """For the duration of one command: the ``safechem`` loggers at `level`, written to stderr
    as ``LEVEL logger: message``; worker processes follow through ``SAFECHEM_LOG_LEVEL``.
    Everything is restored afterwards (`main` may run many times in one process)."""
    logger = logging.getLogger(LOGGER)
    handler = command_handler()  # the current sys.stderr
    saved = (logger.level, logger.propagate, os.environ.get(LEVEL_ENV))
    logger.addHandler(handler)
    logger.setLevel(level)
    logger.propagate = False  # one line per record, whatever the root logger has
    os.environ[LEVEL_ENV] = logging.getLevelName(level)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(saved[0])
        logger.propagate = saved[1]
        if saved[2] is None:
            os.environ.pop(LEVEL_ENV, None)
        else:
            os.environ[LEVEL_ENV] = saved[2]
