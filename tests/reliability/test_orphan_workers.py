"""Pool workers end when the process that started them is killed (no orphans on the cores)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.slow  # starts worker processes and kills their parents

PARENT = r"""
import concurrent.futures as cf, multiprocessing as mp, os, sys, time
from safechem_core.workers import exit_with_parent

def busy(_):
    print(os.getpid(), flush=True)
    time.sleep(120)

if __name__ == "__main__":
    with_watch = sys.argv[1] == "1"
    kw = {"initializer": exit_with_parent, "initargs": (os.getpid(),)} if with_watch else {}
    pool = cf.ProcessPoolExecutor(1, mp_context=mp.get_context(sys.argv[2]), **kw)
    pool.submit(busy, 0)
    time.sleep(120)
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (exited, not yet reaped) counts as gone
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize(
    ("watch", "method"), [(True, "spawn"), (True, "forkserver"), (False, "spawn")]
)
def test_worker_exits_when_its_parent_is_killed(tmp_path, watch: bool, method: str) -> None:
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    proc = subprocess.Popen(
        [sys.executable, str(script), "1" if watch else "0", method],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    worker = int(proc.stdout.readline())
    proc.kill()  # SIGKILL: the pool gets no chance to shut down
    proc.wait()
    deadline = time.monotonic() + 5.0
    while _alive(worker) and time.monotonic() < deadline:
        time.sleep(0.1)
    try:
        # with the initializer the worker is gone within its poll; without, it lives on
        assert _alive(worker) is (not watch)
    finally:
        if _alive(worker):
            os.kill(worker, 9)
