"""The receiver's rules (spec/BRIDGE.md section 6) on the socket-free core, with a fake clock."""

from __future__ import annotations

import pytest

from safechem_core.bridge import DROP_KINDS, ReceiverCore, encode, make_packet

Q = (0.1, -0.2, 0.3, -1.5, 0.0, 1.6, 0.4)


def pkt(seq: int, session: int = 0xA, q: tuple[float, ...] = Q, width: float = 0.03) -> bytes:
    return encode(
        make_packet(
            session_id=session,
            sequence=seq,
            timestamp_ns=seq,
            source="learned",
            joint_targets=q,
            gripper_width_m=width,
        )
    )


def assert_counters_add_up(core: ReceiverCore) -> None:
    c = core.counters()
    assert c.received == c.applied + sum(getattr(c, k) for k in DROP_KINDS)


def test_before_any_packet_it_waits_with_no_targets_and_never_holds() -> None:
    core = ReceiverCore(0.1)
    s = core.status(0.0)
    assert (s.state, s.holding) == ("waiting", False)
    assert s.joint_targets is None and s.gripper_width_m is None
    assert "no valid packet yet" in s.message
    assert core.deadline_s is None and core.check(100.0) is None
    assert core.status(100.0).state == "waiting" and core.counters().holds == 0


def test_it_holds_the_last_targets_exactly_when_the_timeout_runs_out() -> None:
    core = ReceiverCore(0.1)
    assert core.accept(pkt(0), 1.0).applied
    q2 = (0.11, -0.21, 0.31, -1.49, 0.01, 1.61, 0.41)  # within the 20 ms velocity bound
    assert core.accept(pkt(1, q=q2, width=0.05), 1.02).applied
    assert core.deadline_s == pytest.approx(1.12)
    assert core.check(1.1199) is None and not core.status(1.1199).holding
    hold = core.check(1.12)
    assert hold is not None and hold.kind == "hold"
    assert hold.message.startswith("hold: no valid packet for 100 ms")
    s = core.status(1.5)
    assert s.holding and s.state == "holding"
    assert s.joint_targets == q2 and s.gripper_width_m == 0.05  # the last applied, not the first
    assert s.since_valid_s == pytest.approx(0.48)
    assert core.check(1.6) is None  # reported once
    assert core.counters().holds == 1


def test_only_applied_packets_keep_the_link_alive() -> None:
    core = ReceiverCore(0.1)
    good = pkt(5)
    core.accept(good, 0.0)
    assert core.accept(good, 0.03).kind == "duplicate"
    assert core.accept(pkt(4), 0.05).kind == "out_of_order"
    assert core.accept(good[:-1] + bytes([good[-1] ^ 1]), 0.07).kind == "bad_crc"
    assert core.accept(b"junk-datagram", 0.09).kind == "bad_magic"
    assert core.check(0.1) is not None
    assert_counters_add_up(core)


def test_a_valid_packet_ends_the_hold() -> None:
    core = ReceiverCore(0.1)
    core.accept(pkt(0), 0.0)
    assert core.check(0.2) is not None
    v = core.accept(pkt(1), 0.35)
    assert v.applied and v.resumed_after_s == pytest.approx(0.35)
    assert "resumed after 350 ms" in v.message
    assert core.status(0.36).state == "active"
    c = core.counters()
    assert (c.holds, c.resumes) == (1, 1)


def test_a_gap_nobody_polled_still_counts_as_a_hold() -> None:
    core = ReceiverCore(0.1)
    core.accept(pkt(0), 0.0)
    v = core.accept(pkt(1), 0.5)
    assert v.applied and v.resumed_after_s == pytest.approx(0.5)
    assert (core.counters().holds, core.counters().resumes) == (1, 1)


def test_sequence_rules_within_a_session() -> None:
    core = ReceiverCore(0.1)
    kinds = [core.accept(pkt(s), 0.001 * i).kind for i, s in enumerate([3, 7, 7, 5, 8, 8, 2, 20])]
    assert kinds == [
        "applied",  # first packet: any sequence number starts the session
        "applied",  # gaps (lost packets) are fine
        "duplicate",
        "out_of_order",
        "applied",
        "duplicate",
        "out_of_order",
        "applied",
    ]
    assert core.last_sequence == 20
    assert_counters_add_up(core)


def test_a_new_session_resets_tracking_and_the_old_one_is_refused() -> None:
    core = ReceiverCore(0.1)
    assert core.accept(pkt(100, session=1), 0.0).applied
    assert core.accept(pkt(0, session=2), 0.05).kind == "session_busy"  # session 1 is live
    v = core.accept(pkt(1, session=2), 0.15)  # session 1 timed out: the restart takes over
    assert v.applied and core.session_id == 2
    assert core.accept(pkt(101, session=1), 0.16).kind == "stale_session"
    assert core.accept(pkt(1, session=2), 0.17).kind == "duplicate"
    assert core.accept(pkt(2, session=2), 0.18).applied
    c = core.counters()
    assert (c.session_changes, c.stale_session, c.session_busy, c.applied) == (1, 1, 1, 3)
    assert_counters_add_up(core)


def test_retired_sessions_are_remembered_up_to_the_configured_number() -> None:
    core = ReceiverCore(0.1, retired_sessions=2)
    for i, session in enumerate([1, 2, 3, 4]):
        assert core.accept(pkt(0, session=session), 0.2 * i).applied  # each after a timeout
    assert core.accept(pkt(1, session=3), 1.0).kind == "stale_session"
    assert core.accept(pkt(1, session=2), 1.0).kind == "stale_session"
    # session 1 fell out of the memory: after the timeout it may take over again (spec: risk)
    assert core.accept(pkt(1, session=1), 1.0).applied
    assert core.counters().session_changes == 4


def test_timeout_must_be_positive() -> None:
    with pytest.raises(ValueError, match="timeout_s"):
        ReceiverCore(0.0)
