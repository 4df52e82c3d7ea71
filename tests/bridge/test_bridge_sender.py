"""The sender: numbering, the Shield-shaped entry point, refusal of bad commands, pacing."""

from __future__ import annotations

import select
import socket
from collections.abc import Iterator
from types import SimpleNamespace

import numpy as np
import pytest

from safechem_core.bridge import BridgeSender, Pacer, Source, decode
from safechem_core.errors import BridgeError, PacketError

HOME = (0.0, 0.0, 0.0, -1.5708, 0.0, 1.5708, -0.7854)


@pytest.fixture
def listener() -> Iterator[socket.socket]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    try:
        yield sock
    finally:
        sock.close()


def recv(sock: socket.socket, wait_s: float = 2.0) -> bytes | None:
    ready, _, _ = select.select([sock], [], [], wait_s)
    return sock.recv(4096) if ready else None


def test_packets_carry_the_session_and_consecutive_sequence_numbers(
    listener: socket.socket,
) -> None:
    ticks = iter(range(1000, 2000, 7))
    with BridgeSender("127.0.0.1", listener.getsockname()[1], clock_ns=lambda: next(ticks)) as s:
        for i in range(3):
            sent = s.send(HOME, 0.01 * i, ["learned", "backup", "hold"][i])
            got = decode(recv(listener) or b"")
            assert got == sent
            assert (got.session_id, got.sequence) == (s.session_id, i)
            assert got.source == Source(i) and got.gripper_width_m == 0.01 * i
        assert s.sent == 3 and s.next_sequence == 3
    other = BridgeSender("127.0.0.1", 9)
    assert other.session_id != s.session_id  # random per session (2**-32 chance of a clash)
    other.close()


def test_send_shield_takes_the_env_row_and_its_source_label(listener: socket.socket) -> None:
    action = np.array(
        [
            [*HOME, 0.02],
            [0.5, -0.5, 0.25, -2.0, 0.1, 2.0, 1.0, 0.07],
        ]
    )
    with BridgeSender("127.0.0.1", listener.getsockname()[1]) as s:
        s.send_shield(action, ["learned", "backup"], env=1)
        got = decode(recv(listener) or b"")
        assert got.joint_targets == tuple(action[1, :7]) and got.gripper_width_m == 0.07
        assert got.source is Source.BACKUP
        info = SimpleNamespace(source=["backup", "hold"])  # the Shield's ShieldInfo shape
        s.send_shield(action, info, env=1)
        assert decode(recv(listener) or b"").source is Source.HOLD
        s.send_shield(action, {"source": ["learned", "backup"]}, env=0)
        assert decode(recv(listener) or b"").source is Source.LEARNED
        s.send_shield(action[0], "hold")
        got = decode(recv(listener) or b"")
        assert got.joint_targets == tuple(action[0, :7]) and got.source is Source.HOLD
        with pytest.raises(PacketError, match="env=2"):
            s.send_shield(action, ["learned", "backup"], env=2)
        with pytest.raises(PacketError, match="shape"):
            s.send_shield(np.zeros((2, 7)), "learned")


def test_a_bad_command_sends_nothing_and_uses_no_sequence_number(listener: socket.socket) -> None:
    with BridgeSender("127.0.0.1", listener.getsockname()[1]) as s:
        with pytest.raises(PacketError, match=r"joint_targets\[3\]"):
            s.send((0.0, 0.0, 0.0, 0.5, 0.0, 1.0, 0.0), 0.02, "learned")  # joint 4 > -0.1518
        with pytest.raises(PacketError, match="not finite"):
            s.send(HOME, float("nan"), "learned")
        assert s.next_sequence == 0 and s.sent == 0
        assert recv(listener, 0.05) is None
        s.send(HOME, 0.02, "learned")
        assert decode(recv(listener) or b"").sequence == 0


def test_run_paces_the_steps_and_stops_when_told(listener: socket.socket) -> None:
    with BridgeSender("127.0.0.1", listener.getsockname()[1], rate_hz=500.0) as s:
        n = s.run(lambda tick: (HOME, 0.001 * tick, "learned"), n_steps=5)
        assert n == 5
        assert [decode(recv(listener) or b"").gripper_width_m for _ in range(5)] == [
            0.001 * t for t in range(5)
        ]
        assert s.run(lambda tick: None) == 0
        assert s.run(lambda tick: (HOME, 0.0, "backup") if tick < 2 else None) == 2


class FakeTime:
    def __init__(self) -> None:
        self.now = 10.0
        self.slept: list[float] = []

    def clock(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        self.slept.append(dt)
        self.now += dt


def test_pacer_keeps_an_absolute_schedule() -> None:
    t = FakeTime()
    pacer = Pacer(50.0, clock=t.clock, sleep=t.sleep)
    assert pacer.wait() == 0.0  # first tick: now
    t.now += 0.005  # the step took 5 ms
    pacer.wait()
    assert t.now == pytest.approx(10.02)  # slept the remaining 15 ms, not a full period
    t.now += 0.025  # a slow step: 5 ms late for the next tick, served at once
    assert pacer.wait() == pytest.approx(0.005)
    assert t.now == pytest.approx(10.045) and len(t.slept) == 1
    pacer.wait()
    assert t.now == pytest.approx(10.06)  # back on the 20 ms grid
    t.now += 0.5  # stalled for many periods: resynchronise instead of bursting
    pacer.wait()
    assert pacer.overruns == 1
    start = t.now
    pacer.wait()
    assert t.now == pytest.approx(start + 0.02)


@pytest.mark.parametrize(
    ("host", "port", "match"),
    [
        ("127.0.0.1", 0, "port=0"),
        ("127.0.0.1", 70000, "port=70000"),
        ("", 5000, "empty"),
        ("no-such-host.invalid", 5000, "does not resolve"),
    ],
)
def test_bad_addresses_raise_a_bridge_error(host: str, port: int, match: str) -> None:
    with pytest.raises(BridgeError, match=match):
        BridgeSender(host, port)


def test_bad_rate_and_session_raise() -> None:
    with pytest.raises(BridgeError, match="rate_hz"):
        BridgeSender("127.0.0.1", 9, rate_hz=0.0)
    with pytest.raises(BridgeError, match="session_id"):
        BridgeSender("127.0.0.1", 9, session_id=1 << 32)
