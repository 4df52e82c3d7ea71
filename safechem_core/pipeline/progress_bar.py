"""A progress bar for the pipeline's long loops, shown only where a person watches."""

from __future__ import annotations

from typing import Any


class Bar:
    """A tqdm progress bar when enabled and stderr is a terminal, else silent (a bar written
    into a pipe or a log file is noise); callable with an executor outcome."""

    def __init__(self, total: int, desc: str, enabled: bool = True, force: bool = False) -> None:
        """`force`: draw it even when stderr is not a terminal (the CLI's ``--progress``)."""
        import sys

        self._bar = None
        if enabled and total > 0 and (force or sys.stderr.isatty()):
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=desc, leave=False, dynamic_ncols=True)

    def __call__(self, _outcome: Any = None) -> None:
        if self._bar is not None:
            self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
