"""Worker processes: one way to start them, and they neither hang nor outlive their owner.

`process_pool(workers)` is the SDK's one process pool: a `concurrent.futures.ProcessPoolExecutor`
on the "spawn" start method (no forked copies of torch / MuJoCo state) whose workers run
`exit_with_parent`. It is an executor, not a `multiprocessing.Pool`, because a worker killed
mid-task (out of memory, SIGKILL) makes `multiprocessing.Pool.map` wait forever for a result
that never comes, while the executor marks the pool broken and every pending future raises
`BrokenProcessPool`. `map_jobs` runs jobs on such a pool in order and turns a broken pool into
`WorkerProcessDied`, whose message names the fix.

A worker also keeps running its current task when its parent is killed (SIGKILL, or SIGTERM
before the pool could shut down): measured here, the two evaluation workers of a killed
`safechem-shield demo` went on using the cores for 40 minutes. `exit_with_parent` is the pools'
initializer: a daemon thread that ends the worker as soon as its parent is gone.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import TypeVar

from .errors import SafechemError
from .logs import follow_command_in_worker

J = TypeVar("J")
R = TypeVar("R")


class WorkerProcessDied(SafechemError, RuntimeError):
    """A worker process of a pool died before it returned (killed by the OS, SIGKILL, a crash
    in native code); the pool is unusable and the work is lost."""


#: the most worker processes the SDK starts unasked: each loads torch, the simulators and
#: the IK (about half a GB), and the demo's work comes in a few dozen pieces
DEFAULT_MAX_WORKERS = 4


def default_workers(cap: int = DEFAULT_MAX_WORKERS) -> int:
    """Worker processes for work the SDK spreads unasked (the demo's demonstrations and its
    evaluation cells): one per CPU core, at most `cap`; 1 on a one-core machine."""
    return max(1, min(os.cpu_count() or 1, cap))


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


#: the thread-count variables of the numeric libraries a worker may load (torch's OpenMP,
#: MKL, OpenBLAS)
THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def share_cores(threads: int) -> None:
    """Pool initializer part: cap this worker's numeric threads at `threads` (its share of the
    cores), unless the user set the variables. Measured: two evaluation workers on 2 cores
    that each ran torch's two default threads took 224 s for the demo's sweep, where one
    process took 126 s; spinning threads that wait for a core burn it."""
    if any(name in os.environ for name in THREAD_ENV):
        return  # the user's word (inherited from the pool's owner)
    for name in THREAD_ENV:
        os.environ[name] = str(threads)  # read when torch is imported, after this
    torch = sys.modules.get("torch")  # already imported ("fork", or imported by __main__)
    if torch is not None:
        torch.set_num_threads(threads)


def _start_worker(owner_pid: int, threads: int) -> None:
    exit_with_parent(owner_pid)
    share_cores(threads)
    follow_command_in_worker()


@contextlib.contextmanager
def process_pool(workers: int, *, start_method: str = "spawn") -> Iterator[ProcessPoolExecutor]:
    """A `ProcessPoolExecutor` of `workers` processes whose workers end with this process,
    each with its share of the cores (`share_cores`).

    Leaving the block waits for the submitted tasks (``shutdown(wait=True)``); a pool whose
    worker died is already torn down, so that does not wait either.

    Args:
        workers: number of worker processes, >= 1.
        start_method: the multiprocessing start method ("spawn" unless a setting says
            otherwise: the pipeline's ``executor.start_method``).
    """
    ctx = mp.get_context(start_method)
    threads = max(1, (os.cpu_count() or 1) // max(1, workers))
    with ProcessPoolExecutor(
        workers, mp_context=ctx, initializer=_start_worker, initargs=(os.getpid(), threads)
    ) as pool:
        yield pool


def map_jobs(
    pool: ProcessPoolExecutor | None,
    fn: Callable[[J], R],
    jobs: Iterable[J],
    *,
    what: str = "pool",
    fix: str = "use fewer workers, or workers=1 to run in this process.",
) -> list[R]:
    """``[fn(job) for job in jobs]`` on the pool's workers, results in the order of `jobs`.

    With `pool` None the jobs run here, one after the other. A job's own exception is
    re-raised unchanged (the first one in job order).

    Args:
        fn: a module-level (picklable) function.
        what: what the workers do, for the message (``"demo-collection"``: "a demo-collection
            worker process died ...").
        fix: the fix the message names.

    Raises:
        WorkerProcessDied: a worker died before its job returned; the remaining jobs are
            cancelled.
    """
    if pool is None:
        return [fn(job) for job in jobs]
    futures: list[Future[R]] = [pool.submit(fn, job) for job in jobs]
    try:
        return [f.result() for f in futures]
    except BrokenProcessPool as exc:
        raise WorkerProcessDied(
            f"a {what} worker process died before it returned ({exc}); it may have run out of "
            f"memory or been killed. Fix: {fix}"
        ) from exc
    finally:
        for f in futures:
            f.cancel()  # no-op for the finished and the running ones
