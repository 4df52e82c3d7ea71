"""Version 2 (HMAC-SHA256), sessions, bounded sequence advance, the rate limit and hold reports.

Each test backs a "bridge" row of docs/results/fault_injection.md.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np
import pytest

from safechem_core.bridge import (
    DROP_KINDS,
    PACKET_SIZE_AUTH,
    BridgeSender,
    ReceiverCore,
    decode,
    encode,
    load_key,
    make_packet,
)
from safechem_core.bridge.wire import JOINT_LOWER_RAD, JOINT_UPPER_RAD, WireRejection
from safechem_core.errors import BridgeError, PacketError
from safechem_core.robot import load_description

SPEC = (Path(__file__).resolve().parents[2] / "spec" / "BRIDGE.md").read_text(encoding="utf-8")
KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
Q = (0.1, -0.2, 0.3, -1.5, 0.0, 1.6, 0.4)
VMAX = np.asarray(load_description().joint_vel_limit)
EXAMPLE = dict(
    session_id=0x5AFEC0DE,
    sequence=42,
    timestamp_ns=1_000_000_000,
    source="backup",
    joint_targets=[0.0, -0.5, 0.25, -2.0, 0.125, 1.5, -0.75],
    gripper_width_m=0.04,
)


def pkt(
    seq: int, session: int = 0xA, q: tuple[float, ...] = Q, key: bytes | None = KEY, flags: int = 0
) -> bytes:
    p = make_packet(
        session_id=session,
        sequence=seq,
        timestamp_ns=seq,
        source="learned",
        joint_targets=q,
        gripper_width_m=0.03,
        version=2 if key is not None else 1,
        flags=flags,
    )
    return encode(p, key)


def plain_hmac_sha256(key: bytes, msg: bytes) -> bytes:
    """RFC 2104 written out with hashlib only (the reference for the wire's `hmac` use)."""
    block = key.ljust(64, b"\0")
    inner = hashlib.sha256(bytes(b ^ 0x36 for b in block) + msg).digest()
    return hashlib.sha256(bytes(b ^ 0x5C for b in block) + inner).digest()


def counters_add_up(core: ReceiverCore) -> None:
    c = core.counters()
    assert c.received == c.applied + sum(getattr(c, k) for k in DROP_KINDS)


def test_version_2_matches_the_spec_test_vector() -> None:
    block = SPEC[SPEC.index("### Test vector, version 2") :]
    lines = re.findall(r"^([0-9a-f]{4})  ((?:[0-9a-f]{2} ?)+)$", block, flags=re.M)[:8]
    dump = bytes.fromhex("".join(hexes for _, hexes in lines))
    assert len(dump) == PACKET_SIZE_AUTH == 124
    assert encode(make_packet(**EXAMPLE, version=2), KEY) == dump
    assert dump[92:] == plain_hmac_sha256(KEY, dump[:92])
    p = decode(dump, KEY)
    assert (p.version, p.sequence, p.session_id) == (2, 42, 0x5AFEC0DE)


def test_version_2_refuses_a_wrong_key_any_flipped_bit_and_a_missing_key() -> None:
    data = pkt(1)
    for k in (OTHER_KEY, None):
        with pytest.raises(WireRejection) as info:
            decode(data, k)
        assert info.value.kind == "bad_auth"
    for bit in range(0, PACKET_SIZE_AUTH * 8, 7):
        flipped = bytearray(data)
        flipped[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(WireRejection):
            decode(bytes(flipped), KEY)


def test_a_receiver_with_a_key_refuses_version_1_unless_allowed() -> None:
    core = ReceiverCore(0.1, key=KEY)
    assert core.accept(pkt(0, key=None), 0.0).kind == "unauthenticated"
    assert core.accept(pkt(0), 0.01).applied
    assert core.accept(pkt(1, key=OTHER_KEY), 0.02).kind == "bad_auth"
    lenient = ReceiverCore(0.1, key=KEY, allow_v1=True)
    assert lenient.accept(pkt(0, key=None), 0.0).applied
    assert ReceiverCore(0.1).accept(pkt(0), 0.0).kind == "bad_auth"  # no key: v2 unreadable
    counters_add_up(core)


def test_encode_and_make_packet_refuse_mismatched_versions_and_flags() -> None:
    with pytest.raises(PacketError, match="version 2 packets need the shared key"):
        encode(make_packet(**EXAMPLE, version=2))
    with pytest.raises(PacketError, match="flags=1 is not allowed in version 1"):
        make_packet(**EXAMPLE, flags=1)
    with pytest.raises(PacketError, match="release\\(\\) needs an authenticated sender"):
        BridgeSender("127.0.0.1", 9).release()


def test_key_files(tmp_path: Path) -> None:
    good = tmp_path / "k"
    good.write_text(KEY.hex() + "\n")
    assert load_key(good) == KEY
    for text, why in (("abc", "not hex"), ("00" * 8, "holds 8 bytes")):
        bad = tmp_path / "bad"
        bad.write_text(text)
        with pytest.raises(BridgeError, match=why):
            load_key(bad)
    with pytest.raises(BridgeError, match="cannot be read"):
        load_key(tmp_path / "missing")


def test_a_spoofed_max_sequence_cannot_lock_the_sender_out() -> None:
    for key in (None, KEY):
        core = ReceiverCore(0.1, key=key)
        assert core.accept(pkt(0, key=key), 0.0).applied
        assert core.accept(pkt(2**64 - 1, key=key), 0.01).kind == "seq_jump"
        assert core.accept(pkt(1, key=key), 0.02).applied  # the real sender goes on
        assert core.accept(pkt(10_000, key=key), 0.03).kind == "seq_jump"
        # a real sender back after 60 s of loss is followed again (50 Hz: seq + 3000)
        assert core.accept(pkt(3001, key=key), 60.0).applied
        counters_add_up(core)


def test_a_new_session_cannot_take_over_a_live_one() -> None:
    core = ReceiverCore(0.1)
    assert core.accept(pkt(0, session=1, key=None), 0.0).applied
    for i in range(20):
        assert core.accept(pkt(0, session=100 + i, key=None), 0.001 * i).kind == "session_busy"
    assert core.session_id == 1 and core.counters().session_changes == 0
    assert core.accept(pkt(1, session=1, key=None), 0.05).applied
    assert core.accept(pkt(0, session=2, key=None), 0.16).applied  # after the timeout
    assert core.counters().session_changes == 1


def test_an_explicit_handover_frees_the_receiver_at_once() -> None:
    core = ReceiverCore(0.1, key=KEY)
    assert core.accept(pkt(0, session=1), 0.0).applied
    assert core.accept(pkt(1, session=1, flags=1), 0.02).applied  # end of session
    assert core.accept(pkt(0, session=2), 0.03).applied
    assert core.accept(pkt(2, session=1), 0.04).kind == "stale_session"


def test_old_sessions_stay_refused_after_many_session_changes() -> None:
    core = ReceiverCore(0.1)
    t = 0.0
    for session in range(1, 40):
        t += 0.2
        assert core.accept(pkt(0, session=session, key=None), t).applied
    for session in range(1, 39):
        assert core.accept(pkt(5, session=session, key=None), t + 0.01).kind == "stale_session"


def _envelope_range() -> tuple[tuple[float, ...], tuple[float, ...]]:
    from safechem_core.envelope import resolve_limits
    from safechem_core.schemas import EnvelopeConfig

    lim = resolve_limits(EnvelopeConfig(), "fp3")
    return tuple(lim.lower.tolist()), tuple(lim.upper.tolist())


def test_targets_outside_the_joint_range_are_clamped_into_the_envelope() -> None:
    core = ReceiverCore(0.1)
    lower, upper = _envelope_range()
    # the wire format already refuses targets outside the joint limits (100 rad cannot be
    # encoded or decoded); inside them but within the envelope's margin is clamped, even in
    # the first packet
    far = tuple(
        (hi - 0.005) if i % 2 == 0 else (lo + 0.005)
        for i, (lo, hi) in enumerate(zip(JOINT_LOWER_RAD, JOINT_UPPER_RAD))
    )
    v = core.accept(pkt(0, q=far, key=None), 0.0)
    assert v.applied and v.rate_limited and v.targets is not None
    want = [hi if i % 2 == 0 else lo for i, (lo, hi) in enumerate(zip(lower, upper))]
    np.testing.assert_allclose(v.targets, want)
    assert all(lo <= q <= hi for q, lo, hi in zip(v.targets, lower, upper))


def test_the_targets_ramp_within_the_acceleration_bound_and_never_overshoot() -> None:
    core = ReceiverCore(0.1)
    low, high = _envelope_range()
    start = np.asarray([(lo + hi) / 2 for lo, hi in zip(low, high)])
    goal = np.asarray(high)
    assert core.accept(pkt(0, q=tuple(start), key=None), 0.0).applied
    acc = np.asarray(core.acceleration)
    prev, rate = start, np.zeros(7)
    for i in range(1, 200):  # the upper limit asked for every period
        q = np.asarray(core.accept(pkt(i, q=tuple(goal), key=None), 0.02 * i).targets)
        new_rate = (q - prev) / 0.02
        # speeding up by at most a * dt per period, never above the velocity limit
        assert np.all(np.abs(new_rate) <= np.maximum(np.abs(rate), 0) + acc * 0.02 + 1e-9)
        assert np.all(np.abs(new_rate) <= VMAX + 1e-9)
        assert np.all(q <= goal + 1e-12)  # never pushed past what was asked
        prev, rate = q, new_rate
    np.testing.assert_allclose(prev, goal)  # and it gets there


def test_a_full_range_jump_is_rate_limited_to_one_period() -> None:
    core = ReceiverCore(0.1)
    low, high = _envelope_range()
    assert core.accept(pkt(0, q=low, key=None), 0.0).applied
    v = core.accept(pkt(1, q=high, key=None), 0.02)
    assert v.applied and v.rate_limited and v.targets is not None
    # from rest the envelope's acceleration bound (a c, then c) or the velocity bound binds
    acc = np.asarray(core.acceleration)
    np.testing.assert_allclose(np.subtract(v.targets, low), np.minimum(VMAX, acc * 0.02) * 0.02)
    assert core.status(0.03).joint_targets == v.targets
    assert core.counters().rate_limited == 1


def test_473_alternating_commands_in_12_ms_barely_move_the_targets() -> None:
    core = ReceiverCore(0.1)
    home = (0.0, 0.0, 0.0, -1.57, 0.0, 1.57, -0.78)
    assert core.accept(pkt(0, q=home, key=None), 0.0).applied
    start = np.asarray(home)
    lo, hi = np.asarray(JOINT_LOWER_RAD), np.asarray(JOINT_UPPER_RAD)
    for i in range(1, 474):
        q = tuple(hi if i % 2 else lo)
        core.accept(pkt(i, q=q, key=None), 0.02 + 0.012 * i / 473)
    q_now = np.asarray(core.status(0.033).joint_targets)
    # never more than the velocity limit times the time since the first packet (+ one period)
    assert np.all(np.abs(q_now - start) <= VMAX * (0.032 + 1e-9))


def test_a_hold_that_ends_with_a_late_datagram_is_reported_with_start_and_end() -> None:
    core = ReceiverCore(0.1)
    assert core.accept(pkt(0, key=None), 1.0).applied
    late = core.accept(pkt(1, key=None), 1.5)  # nobody polled in between
    (hold,) = core.take_events()
    assert hold.kind == "hold" and hold.hold_start_s == pytest.approx(1.1)
    assert late.applied and late.hold_start_s == pytest.approx(1.1) and late.now_s == 1.5
    assert late.resumed_after_s == pytest.approx(0.5) and "hold began at t=1.100" in late.message
    assert core.take_events() == []
    c = core.counters()
    assert (c.holds, c.resumes) == (1, 1)
