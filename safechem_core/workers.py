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


def exit_with_parent(owner_pid: int | None = None, poll_s: float = 0.5) -> None:
    """Pool initializer: end this worker (exit status 1) within `poll_s` of the pool's owner
    `owner_pid` (default: this worker's parent) exiting.

    Two signs, either one enough: the worker's parent changes (it was re-parented: the "spawn"
    and "fork" start methods, where the owner is the parent), or `owner_pid` no longer exists
    (the "forkserver" start method, where the parent is the fork server, which may outlive the
    owner).
    """
    parent = os.getppid()
    owner = parent if owner_pid is None else int(owner_pid)

    def owner_alive() -> bool:
        try:
            os.kill(owner, 0)
        except ProcessLookupError:
            return False
        except PermissionError:  # exists, another user's (the pid was reused)
            return True
        return True

    def watch() -> None:
        while os.getppid() == parent and owner_alive():
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()
