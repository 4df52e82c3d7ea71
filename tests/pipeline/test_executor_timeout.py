"""An unreachable or silent Ray address fails within a bounded time instead of hanging."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest

from safechem_core.errors import ConfigError
from safechem_core.pipeline.config import PipelineConfig
from safechem_core.pipeline.executors import _host_port
from safechem_core.pipeline.rollouts import MAX_CELL_EPISODES, check_counts


def test_address_forms() -> None:
    assert _host_port("10.0.0.5:6379") == ("10.0.0.5", 6379)
    assert _host_port("ray://head:10001") == ("head", 10001)
    assert _host_port("auto") is None
    with pytest.raises(ConfigError, match="not host:port"):
        _host_port("head:port")


@pytest.mark.slow
def test_silent_address_times_out() -> None:
    pytest.importorskip("ray")
    srv = socket.socket()  # accepts TCP connections, never speaks Ray
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    port = srv.getsockname()[1]
    code = (
        "from safechem_core.pipeline.executors import connect_ray\n"
        f"connect_ray('127.0.0.1:{port}', timeout_s=3.0)\n"
    )
    t0 = time.monotonic()
    try:
        proc = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=120
        )
    finally:
        srv.close()
    assert proc.returncode != 0
    assert f"executor.address '127.0.0.1:{port}'" in proc.stderr and "Fix:" in proc.stderr
    # Ray 2.61 hangs on it ("did not answer within 3 s"); in one run of the whole lane it
    # refused at once instead, asking for an auth token ("ray.init failed"): both are bounded
    assert "Ray did not answer within 3 s" in proc.stderr or "ray.init failed" in proc.stderr
    assert time.monotonic() - t0 < 60


def test_cell_episode_bound() -> None:
    cfg = PipelineConfig(evaluation={"n_groups": 1000, "episodes_per_group": 1000})
    with pytest.raises(ConfigError, match=rf"1000 x 1000 = 1000000 exceeds the bound "
                       rf"{MAX_CELL_EPISODES}"):  # fmt: skip
        check_counts(cfg)
