"""Pydantic models of the bridge: its settings and the receiver's counters (spec/schemas/)."""

from __future__ import annotations

from pydantic import Field

from ..schemas import StrictModel

#: the receiver's drop kinds, in the order spec/BRIDGE.md lists them
DROP_KINDS: tuple[str, ...] = (
    "bad_size",
    "bad_magic",
    "bad_version",
    "bad_crc",
    "bad_payload",
    "duplicate",
    "out_of_order",
    "stale_session",
    "bad_auth",
    "unauthenticated",
    "session_busy",
    "seq_jump",
)


class BridgeConfig(StrictModel):
    """Where the bridge talks and how fast (one model for the sender and the receiver)."""

    host: str = Field(
        "127.0.0.1",
        min_length=1,
        description="sender: the receiver's address; receiver: the local address to bind",
    )
    port: int = Field(
        ge=0,
        le=65535,
        description="UDP port; 0 lets a receiver bind any free port (a sender needs 1..65535)",
    )
    rate_hz: float = Field(
        50.0, gt=0.0, le=1000.0, description="sender control rate (paper: 50 Hz policy)"
    )
    timeout_s: float = Field(
        0.1,
        gt=0.0,
        le=60.0,
        description="receiver: hold the last safe targets after this long without a valid packet",
    )
    key_file: str | None = Field(
        None,
        min_length=1,
        description="shared HMAC-SHA256 key (hex text, 32+ bytes): the sender writes version 2; "
        "the receiver demands version 2 (spec/BRIDGE.md section 8)",
    )
    allow_v1: bool = Field(
        False,
        description="receiver with a key_file: accept unauthenticated version 1 packets too "
        "(migration only; never on a robot network)",
    )


class BridgeCounters(StrictModel):
    """What a receiver did with every datagram it read.

    Invariant: ``received == applied + sum of the drop kinds``. `holds`, `resumes`,
    `session_changes` and `rate_limited` count events, not datagrams.
    """

    received: int = Field(0, ge=0, description="datagrams read from the socket")
    applied: int = Field(0, ge=0, description="packets accepted and applied")
    bad_size: int = Field(0, ge=0, description="wrong datagram length")
    bad_magic: int = Field(0, ge=0, description="first 4 bytes are not b'SCS1'")
    bad_version: int = Field(0, ge=0, description="version field unknown to this receiver")
    bad_crc: int = Field(0, ge=0, description="CRC-32 mismatch")
    bad_payload: int = Field(
        0, ge=0, description="well-framed but invalid: limits, non-finite, source, reserved"
    )
    duplicate: int = Field(0, ge=0, description="same session, sequence == last applied")
    out_of_order: int = Field(0, ge=0, description="same session, sequence < last applied")
    stale_session: int = Field(0, ge=0, description="from a session this receiver already left")
    bad_auth: int = Field(
        0, ge=0, description="version 2: HMAC mismatch (wrong key, forged, damaged) or no key"
    )
    unauthenticated: int = Field(
        0, ge=0, description="version 1 packet where the receiver demands authentication"
    )
    session_busy: int = Field(
        0, ge=0, description="a new session while the followed one is still live (not timed out)"
    )
    seq_jump: int = Field(
        0, ge=0, description="same session, sequence further ahead than time allows"
    )
    rate_limited: int = Field(
        0, ge=0, description="applied packets whose targets were rate-limited (a subset of applied)"
    )
    holds: int = Field(0, ge=0, description="times the receiver entered hold")
    resumes: int = Field(0, ge=0, description="times a valid packet ended a hold")
    session_changes: int = Field(0, ge=0, description="times a new sender session took over")

    def dropped(self) -> int:
        """Datagrams dropped, all kinds together."""
        return sum(getattr(self, kind) for kind in DROP_KINDS)

    def drops(self) -> dict[str, int]:
        """Drop kind -> count."""
        return {kind: getattr(self, kind) for kind in DROP_KINDS}
