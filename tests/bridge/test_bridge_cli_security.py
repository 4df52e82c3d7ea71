"""`bridge-listen` with a key, on all interfaces, and stopped by SIGTERM; the sender's refusal of
commands the Shield marked invalid."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from safechem_core.bridge import BridgeSender, encode, make_packet
from safechem_core.errors import PacketError

ROOT = Path(__file__).resolve().parents[2]
HOME = (0.0, 0.0, 0.0, -1.5708, 0.0, 1.5708, -0.7854)
KEY = bytes(range(32))


def listen(*args: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "safechem_core.cli", "bridge-listen", "--json", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def first_event(proc: subprocess.Popen[str], kind: str) -> dict[str, Any]:
    assert proc.stdout is not None
    while True:
        line = proc.stdout.readline()
        assert line, "the listener exited early"
        event: dict[str, Any] = json.loads(line)
        if event["event"] == kind:
            return event


@pytest.mark.slow
def test_sigterm_prints_the_final_counters_and_a_key_demands_version_2(tmp_path: Path) -> None:
    key_file = tmp_path / "bridge.key"
    key_file.write_text(KEY.hex() + "\n")
    key_file.chmod(0o600)
    proc = listen("--port", "0", "--key", str(key_file), "--timeout", "0.05")
    try:
        ready = first_event(proc, "listening")
        assert ready["auth"] == "authenticated v2 only"
        port = ready["port"]
        with BridgeSender("127.0.0.1", port, session_id=5, key=KEY) as sender:
            sender.send(HOME, 0.04, "learned")
            first_event(proc, "applied")
        with BridgeSender("127.0.0.1", port, session_id=6) as plain:  # version 1
            plain.send(HOME, 0.04, "learned")
            first_event(proc, "unauthenticated")
        first_event(proc, "hold")
        with BridgeSender("127.0.0.1", port, session_id=5, key=KEY) as late:
            late.next_sequence = 1
            late.send(HOME, 0.04, "backup")  # a late datagram ends the hold
            end = first_event(proc, "hold_end")
        assert end["hold_end_s"] - end["hold_start_s"] == pytest.approx(end["duration_s"], abs=1e-5)
        assert end["duration_s"] >= 0
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    events = [json.loads(line) for line in out.splitlines()]
    assert events[-2]["event"] == "status" and events[-2]["stopped_by"] == "SIGTERM"
    counters = events[-1]
    assert counters["event"] == "counters"
    assert (counters["applied"], counters["unauthenticated"], counters["resumes"]) == (2, 1, 1)


@pytest.mark.slow
def test_listening_on_all_interfaces_warns() -> None:
    proc = listen("--host", "0.0.0.0", "--port", "0", "--duration", "0.2")
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    events = [json.loads(line) for line in out.splitlines()]
    assert events[0]["event"] == "warning" and "all interfaces" in events[0]["message"]
    assert "warning: listening on all interfaces" in err


def test_allow_v1_needs_a_key(capsys: pytest.CaptureFixture[str]) -> None:
    from safechem_core.cli import main

    assert main(["bridge-listen", "--port", "0", "--allow-v1"]) != 0
    assert "--allow-v1 needs --key" in capsys.readouterr().err


def test_send_shield_refuses_a_command_the_shield_marked_invalid() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
        sink.bind(("127.0.0.1", 0))
        with BridgeSender("127.0.0.1", sink.getsockname()[1]) as sender:
            action = np.array([[*HOME, 0.04], [*HOME, 0.04]])
            info = {"source": ["hold", "learned"], "command_valid": np.array([False, True])}
            with pytest.raises(PacketError, match="marked this command invalid"):
                sender.send_shield(action, info, env=0)
            assert sender.send_shield(action, info, env=1).sequence == 0
            assert sender.sent == 1


def test_a_version_1_packet_still_reads_without_a_key() -> None:
    from safechem_core.bridge import ReceiverCore

    data = encode(
        make_packet(
            session_id=1,
            sequence=0,
            timestamp_ns=0,
            source="learned",
            joint_targets=HOME,
            gripper_width_m=0.0,
        )
    )
    assert ReceiverCore(0.1).accept(data, 0.0).applied
