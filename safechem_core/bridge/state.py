"""The reference receiver's logic as a pure state machine: bytes and a clock in, verdicts out.

No sockets here, so every rule of spec/BRIDGE.md ("Receiver rules") is testable with a fake
clock; `safechem_core.bridge.receiver.BridgeReceiver` wraps this in a UDP socket loop.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Literal

from .config import DROP_KINDS, BridgeCounters
from .wire import Packet, Source, WireRejection, decode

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
    """

    kind: str
    now_s: float
    packet: Packet | None
    message: str
    resumed_after_s: float | None = None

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


class ReceiverCore:
    """Acceptance rules, sequence tracking and the hold timer of the reference receiver.

    Args:
        timeout_s: hold once this long (s) has passed since the last *applied* packet.
        retired_sessions: how many previous session ids to remember and refuse.
    """

    def __init__(self, timeout_s: float = 0.1, *, retired_sessions: int = 16) -> None:
        if not timeout_s > 0.0:
            raise ValueError(f"timeout_s={timeout_s} must be > 0")
        self.timeout_s = float(timeout_s)
        self._counts: dict[str, int] = dict.fromkeys(
            ("received", APPLIED, *DROP_KINDS, "holds", "resumes", "session_changes"), 0
        )
        self._retired: deque[int] = deque(maxlen=max(0, retired_sessions))
        self._session: int | None = None
        self._last_seq = -1
        self._last: Packet | None = None
        self._last_valid_s: float | None = None
        self._holding = False

    # -- datagrams ---------------------------------------------------------------------------

    def accept(self, data: bytes | bytearray | memoryview, now_s: float) -> Verdict:
        """Judge one datagram received at `now_s` (receiver clock, s); apply it if valid.

        Never raises on any input bytes: every datagram ends up in exactly one counter.
        """
        self.check(now_s)  # a gap that nobody polled still counts as a hold
        self._counts["received"] += 1
        try:
            packet = decode(data)
        except WireRejection as exc:
            return self._drop(exc.kind, now_s, None, str(exc))
        if packet.session_id != self._session:
            if packet.session_id in self._retired:
                return self._drop(
                    "stale_session",
                    now_s,
                    packet,
                    f"session {packet.session_id:#010x} was left earlier; packet ignored",
                )
            if self._session is not None:
                self._retired.append(self._session)
                self._counts["session_changes"] += 1
            self._session = packet.session_id
        elif packet.sequence == self._last_seq:
            return self._drop("duplicate", now_s, packet, f"seq {packet.sequence} already applied")
        elif packet.sequence < self._last_seq:
            return self._drop(
                "out_of_order",
                now_s,
                packet,
                f"seq {packet.sequence} is older than the last applied {self._last_seq}",
            )
        return self._apply(packet, now_s)

    def _drop(self, kind: str, now_s: float, packet: Packet | None, message: str) -> Verdict:
        self._counts[kind] += 1
        return Verdict(kind, now_s, packet, f"dropped ({kind}): {message}")

    def _apply(self, packet: Packet, now_s: float) -> Verdict:
        resumed = None
        if self._holding:
            assert self._last_valid_s is not None
            resumed = now_s - self._last_valid_s
            self._holding = False
            self._counts["resumes"] += 1
        self._last_seq = packet.sequence
        self._last = packet
        self._last_valid_s = now_s
        self._counts[APPLIED] += 1
        msg = f"applied seq={packet.sequence} source={packet.source.label}"
        if resumed is not None:
            msg += f" (resumed after {resumed * 1e3:.0f} ms)"
        return Verdict(APPLIED, now_s, packet, msg, resumed)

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
        return Verdict(HOLD, now_s, None, self.status(now_s).message)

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
                f"(seq {last.sequence})"
            )
        else:
            message = f"active: last valid packet {since * 1e3:.0f} ms ago (seq {last.sequence})"
        return ReceiverStatus(
            "holding" if holding else "active",
            holding,
            last.joint_targets,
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
