"""The fault mix of test_bridge_faults (loss, duplication, reordering, corruption) plus spoofed
packets: wrong key, sequence 2^64-1 in the live session, a session hijack while the sender is
live, and replays. None is applied; every one is counted (spec/BRIDGE.md sections 5, 6, 8)."""

from __future__ import annotations

import numpy as np
import pytest

from safechem_core.bridge import (
    DROP_KINDS,
    BridgeSender,
    LossyChannel,
    Packet,
    ReceiverCore,
    encode,
    make_packet,
)

FAULTS = dict(loss=0.10, duplicate=0.05, reorder=0.05, corrupt=0.01)
KEY = bytes(range(32))
WRONG = bytes(range(100, 132))
HOME = (0.0, 0.0, 0.0, -1.5708, 0.0, 1.5708, -0.7854)
#: where each kind of spoof may land; never "applied"
SPOOF_KINDS = {
    "wrong_key": {"bad_auth"},
    "v1_injected": {"unauthenticated"},
    "max_seq": {"seq_jump", "bad_auth"},
    "hijack": {"session_busy", "bad_auth"},
    "replay": {"duplicate", "out_of_order", "stale_session"},
}


def forged(kind: str, key: bytes | None, live_session: int, seq: int) -> bytes:
    session = {"hijack": 0xBAD0BAD, "max_seq": live_session}.get(kind, live_session)
    sequence = 2**64 - 1 if kind == "max_seq" else seq + 1
    version = 1 if key is None else 2
    p = make_packet(
        session_id=session,
        sequence=sequence,
        timestamp_ns=0,
        source="learned",
        joint_targets=(2.7, 1.7, 2.8, -0.2, 2.7, 4.4, 3.0),  # far from the arm: a real attack
        gripper_width_m=0.08,
        version=version,
    )
    return encode(p, key)


@pytest.mark.parametrize("auth", [False, True])
def test_spoofed_packets_are_never_applied_and_all_counted(auth: bool) -> None:
    rng = np.random.default_rng(5)
    key = KEY if auth else None
    core = ReceiverCore(0.1, key=key)
    channel = LossyChannel(**FAULTS, seed=3)
    sender = BridgeSender("127.0.0.1", 9, session_id=0x5E55, key=key)  # encode only
    genuine: dict[bytes, Packet] = {}
    history: list[bytes] = []
    spoofs: dict[str, int] = dict.fromkeys(SPOOF_KINDS, 0)
    now = 0.0
    n_delivered = 0
    for i in range(3000):
        q = np.asarray(HOME) + 0.3 * np.sin(0.01 * i + np.arange(7))
        packet, data = sender.encode(q, 0.04, "learned")
        genuine[data] = packet
        history.append(data)
        now += 0.02
        for d in channel.push(data):
            n_delivered += 1
            v = core.accept(d.data, now)
            if v.applied:
                assert not d.corrupted and d.data in genuine
                assert v.packet == genuine[d.data]
        if i % 7 == 3:  # a spoof of each kind in turn, only while the real session is live
            kinds = [k for k in SPOOF_KINDS if auth or k not in ("wrong_key", "v1_injected")]
            kind = kinds[(i // 7) % len(kinds)]
            if core.status(now).state != "active" and kind == "hijack":
                continue  # v1 after a timeout: a new session may take over (spec section 5)
            if kind == "replay":
                data = history[int(rng.integers(0, max(1, len(history) - 5)))]
            elif kind == "wrong_key":
                data = forged("max_seq", WRONG, sender.session_id, i)
            elif kind == "v1_injected":
                data = forged("max_seq", None, sender.session_id, i)
            else:
                data = forged(kind, WRONG if auth else None, sender.session_id, packet.sequence)
            v = core.accept(data, now)
            assert not v.applied and v.kind in SPOOF_KINDS[kind], (kind, v.kind, v.message)
            spoofs[kind] += 1
    c = core.counters()
    assert c.received == n_delivered + sum(spoofs.values())
    assert c.received == c.applied + sum(getattr(c, k) for k in DROP_KINDS)
    assert core.session_id == sender.session_id and c.session_changes == 0
    assert all(n > 20 for k, n in spoofs.items() if auth or k not in ("wrong_key", "v1_injected"))
    if auth:
        assert c.bad_auth >= spoofs["wrong_key"] + spoofs["max_seq"] + spoofs["hijack"]
        assert c.unauthenticated == spoofs["v1_injected"]
    else:
        assert c.seq_jump == spoofs["max_seq"] and c.session_busy == spoofs["hijack"]
    assert c.duplicate > 50 and c.out_of_order > 50 and channel.stats["corrupted"] > 20
    print("spoof counters:", "auth" if auth else "v1", c.model_dump(), spoofs)
