"""The shared process pool (`safechem_core.workers`): a worker that dies fails the call with a
clear error instead of hanging it (the `multiprocessing.Pool.map` demo collection used before
waited forever for the killed worker's chunk)."""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable
from typing import Any

import pytest

from safechem_core import demos
from safechem_core.errors import SafechemError
from safechem_core.workers import (
    THREAD_ENV,
    WorkerProcessDied,
    map_jobs,
    process_pool,
    share_cores,
)

pytestmark = pytest.mark.slow  # worker processes: seconds each, outside the fast lane

#: generous: two spawned workers import numpy and this module on a loaded 2-core machine. The
#: test only asks that the call returns; a hang is what it guards against.
RETURN_WITHIN_S = 240.0


def _square(x: int) -> int:
    return x * x


def _die_on_3(x: int) -> int:
    if x == 3:
        os.kill(os.getpid(), signal.SIGKILL)
    return x


def _threads_seen(_: int) -> tuple[str | None, int]:
    import torch

    return os.environ.get("OMP_NUM_THREADS"), torch.get_num_threads()


def _warn(x: int) -> int:
    import logging

    logging.getLogger("safechem.shield").warning("clamped in worker %d", x)
    return x


def _raise_on_2(x: int) -> int:
    if x == 2:
        raise ValueError("job 2 is bad")
    return x


def _kill_chunk_1(job: dict[str, Any]) -> list[Any]:
    """Stands in for `demos.run_chunk` in the workers: chunk 1's worker is SIGKILLed, as the
    OOM killer would; the other chunks return no episodes."""
    if job["chunk"] == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    return []


def _returns(call: Callable[[], Any]) -> tuple[Any, BaseException | None]:
    """Run `call` in a daemon thread; fail the test if it has not returned in time."""
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["result"] = call()
        except BaseException as exc:  # handed to the test's thread
            box["error"] = exc

    thread = threading.Thread(target=target, name="pool-call", daemon=True)
    thread.start()
    thread.join(RETURN_WITHIN_S)
    assert not thread.is_alive(), f"the call did not return within {RETURN_WITHIN_S:g} s (hang)"
    return box.get("result"), box.get("error")


def test_map_jobs_keeps_job_order() -> None:
    with process_pool(2) as pool:
        assert map_jobs(pool, _square, [3, 1, 2, 5]) == [9, 1, 4, 25]
    assert map_jobs(None, _square, [3, 1]) == [9, 1]  # no pool: in this process


def test_a_jobs_own_error_is_reraised_unchanged() -> None:
    with process_pool(2) as pool, pytest.raises(ValueError, match="job 2 is bad"):
        map_jobs(pool, _raise_on_2, [1, 2, 3])


def test_a_killed_worker_is_a_clear_error_not_a_hang() -> None:
    def call() -> list[int]:
        with process_pool(2) as pool:
            return map_jobs(pool, _die_on_3, [1, 2, 3, 4], what="test", fix="do X.")

    _, error = _returns(call)
    assert isinstance(error, WorkerProcessDied), error
    assert isinstance(error, SafechemError) and isinstance(error, RuntimeError)
    assert "a test worker process died" in str(error) and "Fix: do X." in str(error)


def test_demo_collection_with_a_killed_worker_raises_instead_of_hanging(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # collect_episodes looks run_chunk up when it runs; the workers unpickle this module's
    # function by name (spawn: they import tests.test_workers_pool)
    monkeypatch.setattr(demos, "run_chunk", _kill_chunk_1)
    _, error = _returns(
        lambda: demos.collect_episodes("toy", "toy", 4, n_envs=2, workers=2, policy="toy")
    )
    assert isinstance(error, WorkerProcessDied), error
    message = str(error)
    assert "demo-collection worker process died" in message
    assert "--workers" in message  # the fix


def test_each_worker_gets_its_share_of_the_cores(monkeypatch: pytest.MonkeyPatch) -> None:
    # two workers that each ran torch's default (one thread a core) made the demo's sweep
    # 1.8x slower on 2 cores than one process
    pytest.importorskip("torch")
    for name in THREAD_ENV:
        monkeypatch.delenv(name, raising=False)  # tests/conftest.py sets it for the suite
    share = max(1, (os.cpu_count() or 1) // 2)
    with process_pool(2) as pool:
        assert map_jobs(pool, _threads_seen, [0, 1]) == [(str(share), share)] * 2


def test_a_thread_count_the_user_set_is_left_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    torch = pytest.importorskip("torch")
    for name in THREAD_ENV:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    before = torch.get_num_threads()
    share_cores(1)  # what a worker's initializer does, here in the test's process
    assert os.environ["OMP_NUM_THREADS"] == "3" and "MKL_NUM_THREADS" not in os.environ
    assert torch.get_num_threads() == before


def test_a_commands_workers_log_as_the_command_does(
    capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A worker of a command (SAFECHEM_LOG_LEVEL set) writes `LEVEL logger: message`, as the
    command's own process does, not the bare message of Python's last-resort handler."""
    monkeypatch.setenv("SAFECHEM_LOG_LEVEL", "WARNING")
    with process_pool(1) as pool:
        assert pool.submit(_warn, 7).result(timeout=RETURN_WITHIN_S) == 7
    err = capfd.readouterr().err
    assert "WARNING safechem.shield: clamped in worker 7" in err
