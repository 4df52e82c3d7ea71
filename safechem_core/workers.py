"""Worker processes that do not outlive the process that started them.

A `concurrent.futures.ProcessPoolExecutor` worker keeps running its current task when its
parent is killed (SIGKILL, or SIGTERM before the pool could shut down): measured here, the two
evaluation workers of a killed `safechem-shield demo` went on using the cores for 40 minutes.
`exit_with_parent` is the pools' initializer: a daemon thread that ends the worker as soon as
its parent is gone.
"""

from __future__ import annotations

import os
import threading
import time


def exit_with_parent(parent_pid: int, poll_s: float = 0.5) -> None:
    """Pool initializer: end this worker (exit status 1) within `poll_s` of `parent_pid`
    exiting (the worker is then re-parented, so ``os.getppid()`` changes)."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()
