"""`safechem-shield bridge-listen`: its errors, and a run fed over loopback."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from safechem_core.bridge import BridgeSender, encode, make_packet
from safechem_core.cli import main

HOME = (0.0, 0.0, 0.0, -1.5708, 0.0, 1.5708, -0.7854)


def error_of(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    code = main(["bridge-listen", *argv])
    err = capsys.readouterr().err
    assert code == 2
    assert "Traceback" not in err
    assert err.startswith("safechem-shield bridge-listen: error: ")
    return err


def test_bad_port_is_one_paragraph(capsys: pytest.CaptureFixture[str]) -> None:
    err = error_of(capsys, ["--port", "70000", "--duration", "0.1"])
    assert "'port' = 70000" in err and "65535" in err


def test_bad_host_is_one_paragraph(capsys: pytest.CaptureFixture[str]) -> None:
    err = error_of(capsys, ["--host", "no-such-host.invalid", "--port", "5000"])
    assert "does not resolve" in err and "Fix:" in err
    err = error_of(capsys, ["--host", "192.0.2.1", "--port", "5000"])  # TEST-NET: not local
    assert "not one of this machine's" in err


def test_address_in_use_is_one_paragraph(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        err = error_of(capsys, ["--port", str(port), "--duration", "0.1"])
    assert f"127.0.0.1:{port}" in err and "in use" in err and "another --port" in err


def test_bad_timeout_and_duration(capsys: pytest.CaptureFixture[str]) -> None:
    assert "timeout_s" in error_of(capsys, ["--port", "0", "--timeout", "0"])
    assert "--duration" in error_of(capsys, ["--port", "0", "--duration", "-1"])


def test_text_output_without_packets(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bridge-listen", "--port", "0", "--duration", "0.05"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("listening on 127.0.0.1:") and out[0].endswith("(hold after 100 ms)")
    assert out[1] == "waiting: no valid packet yet, no targets"
    assert out[-2] == "at exit: waiting: no valid packet yet, no targets"
    assert out[-1].startswith("counters: received=0 applied=0 dropped=0")


@pytest.mark.slow
def test_listen_applies_drops_and_holds() -> None:
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": str(root)}
    args = ["bridge-listen", "--port", "0", "--timeout", "0.1", "--duration", "1.0", "--json"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "safechem_core.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert proc.stdout is not None
        first = json.loads(proc.stdout.readline())
        assert first["event"] == "listening" and first["host"] == "127.0.0.1"
        with BridgeSender("127.0.0.1", first["port"], session_id=77) as sender:
            for i in range(5):
                sender.send(HOME, 0.01 * i, "learned")
        junk = bytearray(
            encode(
                make_packet(
                    session_id=77,
                    sequence=9,
                    timestamp_ns=0,
                    source="backup",
                    joint_targets=HOME,
                    gripper_width_m=0.0,
                )
            )
        )
        replay = bytes(junk)
        junk[40] ^= 0x10
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
            raw.sendto(bytes(junk), ("127.0.0.1", first["port"]))  # corrupted
            raw.sendto(replay, ("127.0.0.1", first["port"]))  # applied (seq 9)
            raw.sendto(replay, ("127.0.0.1", first["port"]))  # duplicate
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    events = [json.loads(line) for line in out.splitlines()]
    kinds = [e["event"] for e in events]
    applied = [e for e in events if e["event"] == "applied"]
    assert [e["seq"] for e in applied] == [0, 1, 2, 3, 4, 9]
    assert applied[0]["joint_targets"] == list(HOME) and applied[-1]["source"] == "backup"
    assert kinds.count("bad_crc") == 1 and kinds.count("duplicate") == 1
    assert kinds.index("hold") > kinds.index("duplicate")
    assert events[-2]["event"] == "status" and events[-2]["state"] == "holding"
    assert events[-2]["message"].startswith("hold: no valid packet for")
    counters = events[-1]
    assert counters["event"] == "counters"
    assert (counters["received"], counters["applied"], counters["dropped"]) == (8, 6, 2)
    assert counters["holds"] == 1
