"""Where tasks run: in this process, in local worker processes, or as Ray tasks.

Every task is a plain picklable call `fn(*args)`. `run_tasks` returns one result per task, in
order; a task whose worker died (or raised) is retried `retries` times in a fresh pool and is
otherwise reported in `TaskOutcome.error` — never silently dropped.

Connecting to a Ray cluster is bounded in time (`connect_ray`): ``ray.init(address=...)`` on
an unreachable or wrong address waits for the cluster without end, so a run on a mistyped
``--address`` would hang instead of failing.
"""

from __future__ import annotations

import concurrent.futures as cf
import functools
import socket
import threading
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from ..errors import ConfigError, DependencyNotInstalled, require
from ..workers import process_pool
from .config import ExecutorSettings

#: seconds to reach a Ray cluster (TCP, then ray.init) before the run fails
CONNECT_TIMEOUT_S = 30.0


@dataclass
class TaskOutcome:
    """One task's result or the reason it has none."""

    key: str
    result: Any = None
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


Task = tuple[str, Callable[..., Any], tuple[Any, ...]]


def run_tasks(
    tasks: Sequence[Task],
    settings: ExecutorSettings,
    on_done: Callable[[TaskOutcome], None] | None = None,
) -> list[TaskOutcome]:
    """Run `(key, fn, args)` tasks; return their outcomes in the order given."""
    outcomes: dict[str, TaskOutcome] = {}
    pending = list(tasks)
    for _attempt in range(settings.retries + 1):
        if not pending:
            break
        if settings.kind == "ray":
            done = _run_ray(pending, settings, on_done)
        elif settings.workers == 0:
            done = _run_inline(pending, on_done)
        else:
            done = _run_pool(pending, settings, on_done)
        outcomes.update(done)
        pending = [t for t in pending if not outcomes[t[0]].ok]
    return [outcomes[key] for key, _, _ in tasks]


def _run_inline(
    tasks: Sequence[Task], on_done: Callable[[TaskOutcome], None] | None
) -> dict[str, TaskOutcome]:
    out: dict[str, TaskOutcome] = {}
    for key, fn, args in tasks:
        _settle(out, key, functools.partial(fn, *args), on_done)
    return out


def _settle(
    out: dict[str, TaskOutcome],
    key: str,
    get: Callable[[], Any],
    on_done: Callable[[TaskOutcome], None] | None,
) -> None:
    """Record one task's outcome: its result, or its error as text (never raised here)."""
    try:
        res = TaskOutcome(key, get())
    except BrokenProcessPool as exc:
        res = TaskOutcome(key, error=f"worker process died ({exc})")
    except Exception as exc:  # RayTaskError, WorkerCrashedError, the task's own error, ...
        res = TaskOutcome(key, error=_describe(exc))
    out[key] = res
    if on_done is not None:
        on_done(res)


def _run_pool(
    tasks: Sequence[Task],
    settings: ExecutorSettings,
    on_done: Callable[[TaskOutcome], None] | None,
) -> dict[str, TaskOutcome]:
    out: dict[str, TaskOutcome] = {}
    workers = max(1, min(settings.workers, len(tasks)))
    # a worker that dies breaks the pool: every unfinished task is reported and retried
    with process_pool(workers, start_method=settings.start_method) as pool:
        futures = {pool.submit(fn, *args): key for key, fn, args in tasks}
        for fut in cf.as_completed(futures):
            _settle(out, futures[fut], fut.result, on_done)
    return out


def _run_ray(
    tasks: Sequence[Task],
    settings: ExecutorSettings,
    on_done: Callable[[TaskOutcome], None] | None,
) -> dict[str, TaskOutcome]:
    ray = require("ray", "ray")
    if not ray.is_initialized():
        if settings.address:
            connect_ray(settings.address, settings.connect_timeout_s)
        else:
            ray.init(num_cpus=settings.ray_num_cpus, include_dashboard=False, log_to_driver=False)
    remote = ray.remote(max_retries=0)(_call)
    refs = {remote.remote(fn, args): key for key, fn, args in tasks}
    out: dict[str, TaskOutcome] = {}
    waiting = list(refs)
    while waiting:
        ready, waiting = ray.wait(waiting, num_returns=1)
        ref = ready[0]
        _settle(out, refs[ref], functools.partial(ray.get, ref), on_done)
    return out


def _host_port(address: str) -> tuple[str, int] | None:
    """``(host, port)`` of ``host:port`` or ``ray://host:port``; None for ``auto`` / ``local``."""
    rest = address.split("://", 1)[1] if "://" in address else address
    host, sep, port = rest.rstrip("/").rpartition(":")
    if not sep:
        return None
    if not port.isdigit() or not host:
        raise ConfigError(
            f"executor.address {address!r} is not host:port or ray://host:port. Fix: e.g. "
            "--address 10.0.0.5:6379 (or ray://10.0.0.5:10001 for Ray Client)."
        )
    return host.strip("[]"), int(port)


def connect_ray(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """``ray.init(address=...)`` that fails within about `timeout_s` seconds.

    First a plain TCP connection to the address (refused or silent: fails at once or after
    `timeout_s`), then ``ray.init`` in a daemon thread waited on for `timeout_s`.

    Raises:
        ConfigError: the address, what happened and the fix.
    """
    ray = require("ray", "ray")
    target = _host_port(address)
    if target is not None:
        try:
            socket.create_connection(target, timeout=timeout_s).close()
        except OSError as exc:
            raise ConfigError(
                f"executor.address {address!r}: cannot reach the Ray cluster at "
                f"{target[0]}:{target[1]} within {timeout_s:g} s ({exc}). Fix: start the "
                "cluster (ray start --head) or correct --address; drop --executor ray to run "
                "locally."
            ) from None
    failure: list[BaseException] = []

    def init() -> None:
        try:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        except BaseException as exc:  # reported on the caller's thread
            failure.append(exc)

    worker = threading.Thread(target=init, name="ray-connect", daemon=True)
    worker.start()
    worker.join(timeout_s)
    if worker.is_alive():
        raise ConfigError(
            f"executor.address {address!r}: a TCP connection opened but Ray did not answer "
            f"within {timeout_s:g} s (is it a Ray head of the same Ray version?). Fix: check "
            "the address and `ray status` on the cluster; drop --executor ray to run locally."
        )
    if failure:
        err = failure[0]
        raise ConfigError(
            f"executor.address {address!r}: ray.init failed ({type(err).__name__}: "
            f"{str(err)[:300]}). Fix: check the address and the cluster's Ray version."
        ) from None


def _call(fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
    return fn(*args)


def _describe(exc: BaseException) -> str:
    last = traceback.format_exception_only(type(exc), exc)[-1].strip()
    return last[:500]


def ray_available() -> bool:
    """Whether Ray can be imported."""
    try:
        require("ray", "ray")
    except DependencyNotInstalled:
        return False
    return True
