"""The reference receiver's logic as a pure state machine: bytes and a clock in, verdicts out.

No sockets here, so every rule of spec/BRIDGE.md ("Receiver rules") is testable with a fake
clock; `safechem_core.bridge.receiver.BridgeReceiver` wraps this in a UDP socket loop.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from .config import DROP_KINDS, BridgeCounters
from .wire import VERSION, Packet, Source, WireRejection, decode

APPLIED = "applied"
HOLD = "hold"
State = Literal["waiting", "active", "holding"]


@dataclass(frozen=True, slots=True)
class Verdict:
    """What the receiver did with one datagram, or a status change (`kind` ``"hold"``).

    Attributes:
        kind: ``"applied"``, ``"hold"`` or one of `DROP_KINDS`.
        now_s: receiver clock (s) when it happened.
        packet: the decoded packet (None when the bytes did not decode, and for ``"hold"``).
        message: one line for a human.
        resumed_after_s: for an applied packet that ended a hold: the gap (s) it ended.
        hold_start_s: for a ``"hold"`` verdict and for the packet that ended a hold: when the
            hold began (the deadline, receiver clock); the hold ends at that packet's `now_s`.
        targets: for an applied packet: the joint targets in force after it (rad), which the
            rate limit may have moved toward the last ones (then `rate_limited`).
        rate_limited: the packet's targets were farther from the last applied ones than the
            joint velocity limits allow in the time since; the receiver applied the nearest
            reachable targets instead.
    """

    kind: str
    now_s: float
    packet: Packet | None
    message: str
    resumed_after_s: float | None = None
    hold_start_s: float | None = None
    targets: tuple[float, ...] | None = None
    rate_limited: bool = False

    @property
    def applied(self) -> bool:
        return self.kind == APPLIED


@dataclass(frozen=True, slots=True)
class ReceiverStatus:
    """The receiver's view at one instant.

    Attributes:
        state: ``"waiting"`` (no valid packet yet: no targets), ``"active"`` or ``"holding"``.
        holding: True while the last safe targets are held for want of a valid packet.
        joint_targets: `(7,)` the targets in force (rad); None while waiting.
        gripper_width_m: the gripper width in force (m); None while waiting.
        source: which controller produced the targets in force.
        since_valid_s: time since the last applied packet (s); None while waiting.
        message: one line for a human.
    """

    state: State
    holding: bool
    joint_targets: tuple[float, ...] | None
    gripper_width_m: float | None
    source: Source | None
    since_valid_s: float | None
    message: str


def _fp3_envelope() -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """The envelope's commandable joint range (the FP3's limits minus its margin, rad) and its
    acceleration bound of the command sequence (rad/s^2, scaled as the Shield's)."""
    from ..envelope import resolve_limits
    from ..schemas import EnvelopeConfig

    lim = resolve_limits(EnvelopeConfig(), "fp3")
    acc = lim.acceleration if lim.acceleration is not None else [math.inf] * len(lim.lower)
    return (
        tuple(float(v) for v in lim.lower),
        tuple(float(v) for v in lim.upper),
        tuple(float(v) for v in acc),
    )


def _fp3_velocity() -> tuple[float, ...]:
    """The FP3 description's joint velocity limits (rad/s): the envelope's, on the robot side."""
    from ..robot import load_description

    return tuple(float(v) for v in load_description().joint_vel_limit)


class ReceiverCore:
    """Acceptance rules, sessions, rate limit and the hold timer of the reference receiver.

    Args:
        timeout_s: hold once this long (s) has passed since the last *applied* packet.
        retired_sessions: how many previous session ids to remember and refuse.
        key: the shared HMAC key: version 2 packets are checked with it and version 1
            packets are refused (`unauthenticated`) unless `allow_v1`. None: version 1 only.
        allow_v1: with a key, accept version 1 packets too (migration only).
        rate_hz: the sender's nominal rate; bounds how far a sequence number may advance.
        velocity_rad_s: per-joint velocity limits of the rate limit (default: the FP3's).
        max_step_s: the most time one packet's rate limit may credit (s); after a gap the
            targets catch up at the velocity limit instead of jumping.
    """

    def __init__(
        self,
        timeout_s: float = 0.1,
        *,
        retired_sessions: int = 4096,
        key: bytes | None = None,
        allow_v1: bool = False,
        rate_hz: float = 50.0,
        velocity_rad_s: Sequence[float] | None = None,
        max_step_s: float = 0.04,
    ) -> None:
        if not timeout_s > 0.0:
            raise ValueError(f"timeout_s={timeout_s} must be > 0")
        if not rate_hz > 0.0 or not max_step_s > 0.0:
            raise ValueError(f"rate_hz={rate_hz} and max_step_s={max_step_s} must be > 0")
        self.timeout_s = float(timeout_s)
        self.key = key
        self.require_auth = key is not None and not allow_v1
        self.rate_hz = float(rate_hz)
        self.max_step_s = float(max_step_s)
        self.velocity = tuple(velocity_rad_s) if velocity_rad_s is not None else _fp3_velocity()
        self.lower, self.upper, self.acceleration = _fp3_envelope()
        self._rate: tuple[float, ...] | None = None  # rad/s of the last applied change
        self._counts: dict[str, int] = dict.fromkeys(
            (
                "received",
                APPLIED,
                *DROP_KINDS,
                "holds",
                "resumes",
                "session_changes",
                "rate_limited",
            ),
            0,
        )
        # an ordered set: refusing a replayed old session must not depend on how many
        # session changes came since (it did with 16 slots: the 17th change let one back in)
        self._retired: OrderedDict[int, None] = OrderedDict()
        self._max_retired = max(0, retired_sessions)
        self._session: int | None = None
        self._released = False
        self._last_seq = -1
        self._last: Packet | None = None
        self._targets: tuple[float, ...] | None = None
        self._last_valid_s: float | None = None
        self._holding = False
        self._events: list[Verdict] = []

    # -- datagrams ---------------------------------------------------------------------------

    def accept(self, data: bytes | bytearray | memoryview, now_s: float) -> Verdict:
        """Judge one datagram received at `now_s` (receiver clock, s); apply it if valid.

        Never raises on any input bytes: every datagram ends up in exactly one counter. A
        hold that began before this datagram (nobody polled) is reported through
        `take_events` before this verdict.
        """
        hold = self.check(now_s)  # a gap that nobody polled still counts as a hold
        if hold is not None:
            self._events.append(hold)
        self._counts["received"] += 1
        try:
            packet = decode(data, self.key)
        except WireRejection as exc:
            return self._drop(exc.kind, now_s, None, str(exc))
        if packet.version == VERSION and self.require_auth:
            return self._drop(
                "unauthenticated",
                now_s,
                packet,
                "version 1 packet, but this receiver demands authenticated version 2",
            )
        refusal = self._sequencing(packet, now_s)
        if refusal is not None:
            return self._drop(refusal[0], now_s, packet, refusal[1])
        return self._apply(packet, now_s)

    def _sequencing(self, packet: Packet, now_s: float) -> tuple[str, str] | None:
        """(kind, message) of a sequencing drop, or None (then a new session is followed)."""
        if packet.session_id in self._retired:
            return "stale_session", f"session {packet.session_id:#010x} was left earlier"
        if packet.session_id != self._session:
            if self._session is not None:
                live = (
                    self._last_valid_s is not None and now_s - self._last_valid_s < self.timeout_s
                )
                if live and not self._released:
                    return "session_busy", (
                        f"session {packet.session_id:#010x} while {self._session:#010x} is live; "
                        f"a new session takes over only after {self.timeout_s * 1e3:.0f} ms of "
                        "silence or the live one's end-of-session packet"
                    )
                self._retire(self._session)
                self._counts["session_changes"] += 1
            self._session = packet.session_id
            self._released = False
            self._last_seq = -1
            return None
        if packet.sequence == self._last_seq:
            return "duplicate", f"seq {packet.sequence} already applied"
        if packet.sequence < self._last_seq:
            return "out_of_order", (
                f"seq {packet.sequence} is older than the last applied {self._last_seq}"
            )
        limit = self.max_advance(now_s)
        if packet.sequence - self._last_seq > limit:
            return "seq_jump", (
                f"seq {packet.sequence} is {packet.sequence - self._last_seq} ahead of the last "
                f"applied {self._last_seq}; at most {limit} can have been sent since"
            )
        return None

    def max_advance(self, now_s: float) -> int:
        """How far the sequence may advance now: twice the nominal rate over the time since
        the last applied packet, plus one second (so a spoofed 2^64-1 cannot lock anyone out,
        and a real sender back from a long loss is followed again)."""
        since = 0.0 if self._last_valid_s is None else max(0.0, now_s - self._last_valid_s)
        return math.ceil(2.0 * self.rate_hz * (since + 1.0))

    def _retire(self, session: int) -> None:
        self._retired[session] = None
        while len(self._retired) > self._max_retired:
            self._retired.popitem(last=False)

    def _drop(self, kind: str, now_s: float, packet: Packet | None, message: str) -> Verdict:
        self._counts[kind] += 1
        return Verdict(kind, now_s, packet, f"dropped ({kind}): {message}")

    def _limit(self, targets: tuple[float, ...], now_s: float) -> tuple[tuple[float, ...], bool]:
        """The targets inside the envelope's joint range (limits minus margin), moved toward
        the last ones within the velocity limits and speeding up within the acceleration
        bound (the Shield's envelope, on the robot side)."""
        inside = tuple(min(max(q, lo), hi) for q, lo, hi in zip(targets, self.lower, self.upper))
        if self._targets is None or self._last_valid_s is None:
            # the first targets: the robot-side node ramps to them
            return inside, inside != tuple(targets)
        credit = min(max(0.0, now_s - self._last_valid_s), self.max_step_s)
        rate = self._rate or (0.0,) * len(inside)
        out = []
        for q, last, v, a, r in zip(inside, self._targets, self.velocity, self.acceleration, rate):
            d = q - last
            # speeding up toward the target by at most a * c over the last rate (slowing down,
            # stopping or turning back are always allowed: never pushed past the target)
            ahead = max(0.0, r if d >= 0 else -r)
            step = min(v, ahead + a * credit) * credit
            out.append(last + min(max(d, -step), step))
        limited = tuple(out)
        return limited, limited != tuple(targets)

    def _rate_of(self, targets: tuple[float, ...], now_s: float) -> tuple[float, ...] | None:
        """The targets' rate of change since the last applied ones (rad/s), None at the first."""
        if self._targets is None or self._last_valid_s is None or self._holding:
            return None
        dt = now_s - self._last_valid_s
        return tuple((q - p) / dt for q, p in zip(targets, self._targets)) if dt > 0 else None

    def _apply(self, packet: Packet, now_s: float) -> Verdict:
        resumed = start = None
        if self._holding:
            assert self._last_valid_s is not None
            resumed = now_s - self._last_valid_s
            start = self._last_valid_s + self.timeout_s
            self._holding = False
            self._counts["resumes"] += 1
            self._rate = None  # the robot held still: the ramp starts from rest
        targets, limited = self._limit(packet.joint_targets, now_s)
        self._rate = self._rate_of(targets, now_s)
        self._last_seq = packet.sequence
        self._last = packet
        self._targets = targets
        self._last_valid_s = now_s
        self._released = packet.ends_session
        self._counts[APPLIED] += 1
        msg = f"applied seq={packet.sequence} source={packet.source.label}"
        if limited:
            self._counts["rate_limited"] += 1
            msg += " (limited to the joint range and velocity limits)"
        if resumed is not None:
            msg += f" (resumed after {resumed * 1e3:.0f} ms; hold began at t={start:.3f} s)"
        return Verdict(APPLIED, now_s, packet, msg, resumed, start, targets, limited)

    def take_events(self) -> list[Verdict]:
        """Status verdicts (a hold that began unpolled) produced inside `accept`, in order."""
        events, self._events = self._events, []
        return events

    # -- time --------------------------------------------------------------------------------

    @property
    def deadline_s(self) -> float | None:
        """When the hold starts if nothing valid arrives (None: waiting, or already holding)."""
        if self._last_valid_s is None or self._holding:
            return None
        return self._last_valid_s + self.timeout_s

    def check(self, now_s: float) -> Verdict | None:
        """Enter hold if the timeout has run out; return the ``"hold"`` verdict when it does."""
        deadline = self.deadline_s
        if deadline is None or now_s < deadline:
            return None
        self._holding = True
        self._counts["holds"] += 1
        return Verdict(HOLD, now_s, None, self.status(now_s).message, hold_start_s=deadline)

    def status(self, now_s: float) -> ReceiverStatus:
        """The state, the targets in force and a one-line message, at `now_s`."""
        if self._last is None or self._last_valid_s is None:
            return ReceiverStatus(
                "waiting", False, None, None, None, None, "waiting: no valid packet yet, no targets"
            )
        since = now_s - self._last_valid_s
        holding = self._holding or since >= self.timeout_s
        last = self._last
        if holding:
            message = (
                f"hold: no valid packet for {since * 1e3:.0f} ms; holding the last safe targets "
                f"(seq {last.sequence}; hold began at t={self._last_valid_s + self.timeout_s:.3f}"
                " s)"
            )
        else:
            message = f"active: last valid packet {since * 1e3:.0f} ms ago (seq {last.sequence})"
        return ReceiverStatus(
            "holding" if holding else "active",
            holding,
            self._targets,
            last.gripper_width_m,
            last.source,
            since,
            message,
        )

    # -- bookkeeping -------------------------------------------------------------------------

    @property
    def session_id(self) -> int | None:
        """The session currently followed (None before the first valid packet)."""
        return self._session

    @property
    def last_sequence(self) -> int | None:
        """Sequence number of the last applied packet of the current session."""
        return None if self._last is None else self._last_seq

    def counters(self) -> BridgeCounters:
        """A snapshot of the counters."""
        return BridgeCounters(**self._counts)
