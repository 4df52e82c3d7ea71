"""The Shield's guards around its components: watchdog threads and output validation.

Nothing here trusts a component: every output is checked for type, dtype (complex, object and
string arrays are refused, never cast) and shape before the Shield reads a number from it, and
every call can run on a watchdog thread with a time budget.
"""

from __future__ import annotations

import concurrent.futures as cf
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .envelope import real_array
from .interfaces import BackupOutput, EstimatorOutput, SwitchDecision
from .layout import ACTION_DIM

__all__ = ["Guard", "Guarded", "Watchdog", "check_backup", "check_decision", "check_estimator"]


class Watchdog:
    """One daemon worker thread that runs the components' calls, so a step can stop waiting.

    A daemon thread (not a ThreadPoolExecutor's) so that a component hung for good can never
    keep the process from exiting. One thread serves the estimator and the backup alike, so
    every library they use (CasADi, MuJoCo, torch) is always called from the same thread, as
    an inline call would be: two components that each use a library that is not thread-safe
    crashed the process (a segfault) when each ran on a thread of its own. `blocked_by` is a
    call that overran and may still be running: the Shield then moves to a fresh worker.
    """

    def __init__(self, name: str) -> None:
        self._jobs: queue.SimpleQueue[tuple[cf.Future[Any], Callable[[], Any]] | None] = (
            queue.SimpleQueue()
        )
        self._thread = threading.Thread(
            target=self._work, name=f"safechem-{name}-watchdog", daemon=True
        )
        self._thread.start()
        self.blocked_by: cf.Future[Any] | None = None

    @property
    def blocked(self) -> bool:
        """A call that overran is still running on this worker."""
        return self.blocked_by is not None and not self.blocked_by.done()

    def _work(self) -> None:
        while (job := self._jobs.get()) is not None:
            future, fn = job
            if future.set_running_or_notify_cancel():
                try:
                    future.set_result(fn())
                except BaseException as exc:  # handed to the caller through the future
                    future.set_exception(exc)

    def submit(self, fn: Callable[[], Any]) -> cf.Future[Any]:
        future: cf.Future[Any] = cf.Future()
        self._jobs.put((future, fn))
        return future

    def close(self) -> None:
        self._jobs.put(None)


@dataclass
class Guarded:
    """The result of one guarded call: the output or the problem, and the wall time."""

    out: Any
    elapsed_s: float
    problem: str | None


class Guard:
    """Runs the components' calls under their budgets on one shared `Watchdog` (never raises).

    A component whose call overran is not called again until that call returns (it may not be
    reentrant); the others move to a fresh worker while the old one is blocked.
    """

    def __init__(self) -> None:
        self._dog: Watchdog | None = None
        self._pending: dict[str, cf.Future[Any]] = {}

    def call(self, what: str, fn: Callable[[], Any], budget_s: float | None) -> Guarded:
        """Run `fn` (inline when `budget_s` is None, else on the worker with the budget)."""
        if budget_s is None:
            return guarded_call(what, fn, None, None)
        pending = self._pending.get(what)
        if pending is not None and not pending.done():
            return Guarded(None, 0.0, f"{what} still running from an earlier overrun (hung)")
        if self._dog is None or self._dog.blocked:
            if self._dog is not None:
                self._dog.close()  # its thread ends once the hung call returns
            self._dog = Watchdog("shield")
        out = guarded_call(what, fn, budget_s, self._dog)
        if self._dog.blocked_by is not None and not self._dog.blocked_by.done():
            self._pending[what] = self._dog.blocked_by
        return out

    def close(self) -> None:
        if self._dog is not None:
            self._dog.close()
            self._dog = None


def guarded_call(
    what: str, fn: Callable[[], Any], budget_s: float | None, dog: Watchdog | None
) -> Guarded:
    """Run `fn` (inline when `budget_s` is None, else on `dog` with the budget); never raises."""
    t0 = time.perf_counter()
    if budget_s is None or dog is None:
        try:
            return Guarded(fn(), time.perf_counter() - t0, None)
        except Exception as exc:
            return Guarded(
                None, time.perf_counter() - t0, f"{what} raised {type(exc).__name__}: {exc}"
            )
    future = dog.submit(fn)
    try:
        out = future.result(timeout=budget_s)
    except cf.TimeoutError:
        dog.blocked_by = future
        elapsed = time.perf_counter() - t0
        return Guarded(
            None,
            elapsed,
            f"{what} overran its step budget ({elapsed * 1e3:.1f} ms > {budget_s * 1e3:.1f} ms)",
        )
    except Exception as exc:
        return Guarded(None, time.perf_counter() - t0, f"{what} raised {type(exc).__name__}: {exc}")
    return Guarded(out, time.perf_counter() - t0, None)


@dataclass
class EstimatorResult:
    """A validated estimator output (float64 arrays) and the envs whose rows are not finite."""

    action: np.ndarray
    sigma2_mon: np.ndarray
    member_actions: np.ndarray | None
    rows_bad: np.ndarray


def check_estimator(
    out: Any, n: int, components: np.ndarray
) -> tuple[EstimatorResult | None, str | None]:
    """Validate an `EstimatorOutput` for `n` envs; `(result, None)` or `(None, problem)`."""
    if not isinstance(out, EstimatorOutput):
        return None, f"estimator returned {type(out).__name__}, not an EstimatorOutput"
    action, why = real_array(out.action, "estimator action", (n, ACTION_DIM))
    if why:
        return None, why
    sigma2, why = real_array(out.sigma2, "estimator sigma2", (n, None))
    if why:
        return None, why
    if sigma2.shape[1] <= int(components.max()):
        return None, (
            f"estimator sigma2 has {sigma2.shape[1]} components; the shield monitors "
            f"{components.tolist()}"
        )
    sigma2_mon = sigma2[:, components]
    members, why = real_array(out.member_actions, "estimator member_actions", (None, n, ACTION_DIM))
    rows_bad = ~(np.all(np.isfinite(action), axis=1) & np.all(np.isfinite(sigma2_mon), axis=1))
    return EstimatorResult(action, sigma2_mon, None if why else members, rows_bad), None


def _labels(value: Any, n: int, name: str) -> tuple[list[str | None], str | None]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        got = f"length {len(value)}" if isinstance(value, (list, tuple)) else type(value).__name__
        return [], f"backup {name} is {got}, expected a list of {n}"
    if not all(v is None or isinstance(v, str) for v in value):
        return [], f"backup {name} holds non-strings"
    return list(value), None


@dataclass
class BackupResult:
    """A validated backup output and the envs whose rows are not finite."""

    action: np.ndarray
    phase: list[str | None]
    unrecoverable: list[str | None]
    rows_bad: np.ndarray


def check_backup(out: Any, n: int, mask: np.ndarray) -> tuple[BackupResult | None, str | None]:
    """Validate a `BackupOutput` for `n` envs (rows in `mask` matter); `(result, problem)`."""
    if not isinstance(out, BackupOutput):
        return None, f"backup returned {type(out).__name__}, not a BackupOutput"
    action, why = real_array(out.action, "backup action", (n, ACTION_DIM))
    if why:
        return None, why
    phase, bad_phase = _labels(out.phase, n, "phase")
    if bad_phase:
        return None, bad_phase
    unrec, bad_unrec = _labels(out.unrecoverable, n, "unrecoverable")
    if bad_unrec:
        return None, bad_unrec
    rows_bad = mask & ~np.all(np.isfinite(action), axis=1)
    return BackupResult(action, phase, unrec, rows_bad), None


def check_decision(
    decision: Any, n: int, a: int
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray] | None, str | None]:
    """Validate a `SwitchDecision`: `((flagged, counts, switch), None)` or `(None, problem)`."""
    if not isinstance(decision, SwitchDecision):
        return None, f"switcher returned {type(decision).__name__}, not a SwitchDecision"
    parts = []
    for name, shape in (("flagged", (n, a)), ("counts", (n, a)), ("switch", (n,))):
        arr, why = real_array(getattr(decision, name), f"switcher {name}", shape)
        if why:
            return None, why
        if not np.all(np.isfinite(arr)):
            return None, f"switcher {name} contains NaN or inf"
        parts.append(arr)
    flagged, counts, switch = parts
    return (flagged != 0, counts.astype(np.int64), switch != 0), None
