"""Loss, duplication, reordering and corruption between sender and receiver (seeded).

The receiver's verdicts are compared with `expected_kinds`, a plain loop written from the
receiver rules of spec/BRIDGE.md that knows, from the channel, which datagrams were damaged.
Sockets are loopback only (127.0.0.1).
"""

from __future__ import annotations

import itertools
import select
import socket
import threading
import time

import numpy as np

from safechem_core.bridge import (
    CORRUPT_KINDS,
    DROP_KINDS,
    JOINT_LOWER_RAD,
    JOINT_UPPER_RAD,
    BridgeReceiver,
    BridgeSender,
    Delivery,
    LossyChannel,
    Packet,
    ReceiverCore,
    Verdict,
)

FAULTS = dict(loss=0.10, duplicate=0.05, reorder=0.05, corrupt=0.01)
LOOPBACK = "127.0.0.1"


def random_command(rng: np.random.Generator) -> tuple[np.ndarray, float, str]:
    lo, hi = np.array(JOINT_LOWER_RAD), np.array(JOINT_UPPER_RAD)
    q = lo + (hi - lo) * rng.random(7)
    return q, float(rng.uniform(0.0, 0.08)), str(rng.choice(["learned", "backup", "hold"]))


def expected_kinds(
    deliveries: list[Delivery],
    sent: dict[bytes, Packet],
    times: list[float] | None = None,
    timeout_s: float = 0.1,
) -> list[str]:
    """The spec's rules, straight: "corrupt" for damaged bytes, else the verdict kind.

    `times`: each delivery's receiver time; a new session takes over only `timeout_s` after
    the last applied packet (without times, sessions never overlap in the run).
    """
    kinds: list[str] = []
    session, last, retired, last_t = None, -1, [], -1e9
    for k, d in enumerate(deliveries):
        now = times[k] if times is not None else 1e9 * k
        if d.corrupted:
            kinds.append("corrupt")
            continue
        p = sent[d.data]
        if p.session_id != session:
            if p.session_id in retired:
                kinds.append("stale_session")
                continue
            if session is not None and now - last_t < timeout_s:
                kinds.append("session_busy")
                continue
            if session is not None:
                retired.append(session)
            session, last, last_t = p.session_id, p.sequence, now
            kinds.append("applied")
        elif p.sequence == last:
            kinds.append("duplicate")
        elif p.sequence < last:
            kinds.append("out_of_order")
        else:
            last, last_t = p.sequence, now
            kinds.append("applied")
    return kinds


def check_run(
    deliveries: list[Delivery],
    verdicts: list[Verdict],
    sent: dict[bytes, Packet],
    core: ReceiverCore,
    times: list[float] | None = None,
) -> dict[str, int]:
    """Every assertion of the fault test; returns the counters for the report."""
    assert len(verdicts) == len(deliveries)
    by_key = {(p.session_id, p.sequence): p for p in sent.values()}
    want_kinds = expected_kinds(deliveries, sent, times)
    for d, v, want in zip(deliveries, verdicts, want_kinds):
        if d.corrupted:
            assert d.data != d.original
            assert v.kind in CORRUPT_KINDS, (v.kind, v.message)  # never applied
        else:
            assert v.kind == want, (v.kind, want, v.message)
        if v.applied:
            assert not d.corrupted and d.data == d.original
            assert v.packet == by_key[(v.packet.session_id, v.packet.sequence)]  # what was sent
    applied = [v.packet for v in verdicts if v.applied]
    for session in {p.session_id for p in applied}:
        seqs = [p.sequence for p in applied if p.session_id == session]
        assert all(b > a for a, b in itertools.pairwise(seqs)), "applied sequence must increase"
    c = core.counters()
    assert c.received == len(deliveries)
    assert c.received == c.applied + sum(getattr(c, k) for k in DROP_KINDS)
    assert c.applied == len(applied)
    assert sum(getattr(c, k) for k in CORRUPT_KINDS) == sum(d.corrupted for d in deliveries)
    return c.model_dump()


def test_faulty_channel_without_sockets() -> None:
    rng = np.random.default_rng(1)
    channel = LossyChannel(**FAULTS, seed=7)
    core = ReceiverCore(0.1)
    sent: dict[bytes, Packet] = {}
    deliveries: list[Delivery] = []
    verdicts: list[Verdict] = []
    times: list[float] = []
    now = 0.0
    # two sender sessions, the second after the first timed out: late packets of the first
    # must not be applied
    first_session: list[bytes] = []
    for session_id in (0x1111, 0x2222):
        now += 0.2
        sender = BridgeSender(LOOPBACK, 9, session_id=session_id)  # encode only, never sends
        for i in range(2500):
            packet, data = sender.encode(*random_command(rng))
            sent[data] = packet
            datagrams = [data]
            if session_id == 0x1111:
                first_session.append(data)
            elif i == 10:
                datagrams += first_session[-5:]  # the old sender's packets, replayed late
            for datagram in datagrams:
                now += 0.02
                for d in channel.push(datagram):
                    deliveries.append(d)
                    times.append(now)
                    verdicts.append(core.accept(d.data, now))
        sender.close()
    for d in channel.flush():
        deliveries.append(d)
        times.append(now)
        verdicts.append(core.accept(d.data, now))
    counters = check_run(deliveries, verdicts, sent, core, times)
    # the faults really happened, each kind of them
    assert channel.stats["lost"] > 400 and channel.stats["corrupted"] > 20
    assert counters["duplicate"] > 50 and counters["out_of_order"] > 50
    assert counters["bad_crc"] > 10 and counters["session_changes"] == 1
    assert counters["stale_session"] > 0
    print("fault counters (no sockets):", counters, channel.stats)


def test_faulty_channel_over_loopback_then_hold_when_the_sender_stops() -> None:
    rng = np.random.default_rng(2)
    channel = LossyChannel(**FAULTS, seed=11)
    timeout_s = 0.1
    sent: dict[bytes, Packet] = {}
    deliveries: list[Delivery] = []
    verdicts: list[Verdict] = []
    with (
        BridgeReceiver(LOOPBACK, 0, timeout_s) as receiver,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as relay_in,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as relay_out,
    ):
        relay_in.bind((LOOPBACK, 0))
        sender = BridgeSender(LOOPBACK, relay_in.getsockname()[1], session_id=0xC0FFEE)
        n_packets = 600
        for _ in range(n_packets):
            packet = sender.send(*random_command(rng))
            ready, _, _ = select.select([relay_in], [], [], 2.0)
            assert ready, "loopback datagram did not arrive at the relay"
            data = relay_in.recv(4096)
            sent[data] = packet
            for d in channel.push(data):
                relay_out.sendto(d.data, receiver.address)
                deliveries.append(d)
            # read what has arrived; bounded wait for the datagrams just relayed
            give_up = time.monotonic() + 2.0
            while receiver.counters().received < len(deliveries) and time.monotonic() < give_up:
                verdicts.extend(v for v in receiver.poll(0.5) if v.kind != "hold")
        for d in channel.flush():
            relay_out.sendto(d.data, receiver.address)
            deliveries.append(d)
        last_sent = time.monotonic()
        # the sender has stopped: serve until the hold, and bounded by 3 s
        tail: list[Verdict] = []
        receiver.run(3.0, on_verdict=tail.append, until=lambda v: v.kind == "hold")
        sender.close()
    verdicts.extend(v for v in tail if v.kind != "hold")
    counters = check_run(deliveries, verdicts, sent, receiver.core)
    assert sender.sent == n_packets and sender.send_errors == 0
    hold = [v for v in tail if v.kind == "hold"]
    assert hold, "the receiver never held after the sender stopped"
    last_applied = max(v.now_s for v in verdicts if v.applied)
    gap = hold[-1].now_s - last_applied
    assert timeout_s <= gap <= timeout_s + 0.5  # not early, and within a generous slack
    assert hold[-1].now_s - last_sent <= timeout_s + 0.5
    assert receiver.status().holding
    assert counters["duplicate"] > 0 and counters["out_of_order"] > 0
    print(f"fault counters (loopback): {counters}; hold {gap * 1e3:.1f} ms after the last packet")


def test_hold_after_a_paced_sender_stops() -> None:
    timeout_s = 0.1
    n_steps = 20
    done = threading.Event()
    with BridgeReceiver(LOOPBACK, 0, timeout_s) as receiver:
        sender = BridgeSender(LOOPBACK, receiver.address[1], rate_hz=100.0)
        q = (0.0, 0.0, 0.0, -1.5708, 0.0, 1.5708, -0.7854)

        def drive() -> None:
            try:
                sender.run(lambda tick: (q, 0.04, "learned"), n_steps=n_steps)
            finally:
                done.set()

        thread = threading.Thread(target=drive, daemon=True)
        seen: list[Verdict] = []
        thread.start()
        receiver.run(
            3.0, on_verdict=seen.append, until=lambda v: v.kind == "hold" and done.is_set()
        )
        thread.join(timeout=3.0)
        sender.close()
    applied = [v for v in seen if v.applied]
    assert [v.packet.sequence for v in applied] == list(range(n_steps))
    holds = [v for v in seen if v.kind == "hold" and v.now_s > applied[-1].now_s]
    assert holds, "no hold after the sender stopped"
    gap = holds[0].now_s - applied[-1].now_s
    assert timeout_s <= gap <= timeout_s + 0.5
    assert holds[0].message.startswith("hold: no valid packet for")
