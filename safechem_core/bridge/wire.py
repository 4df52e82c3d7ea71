"""The bridge's UDP wire format, versions 1 and 2 (spec/BRIDGE.md is the normative text).

Version 1, one datagram per command: 96 bytes, little-endian, no padding::

    off size type     field
      0    4 char[4]  magic b"SCS1"
      4    2 u16      version (1)
      6    1 u8       source: 0 learned, 1 backup, 2 hold
      7    1 u8       reserved, 0
      8    4 u32      session id (random per sender session)
     12    8 u64      sequence number (per session, strictly increasing)
     20    8 u64      sender timestamp, time.monotonic_ns() (ns)
     28   56 f64[7]   joint position targets (rad)
     84    8 f64      gripper opening width (m)
     92    4 u32      CRC-32 (zlib / IEEE 802.3) of bytes 0..91

Version 2 (authenticated) has the same bytes 0..91, except byte 7 (`flags`: bit 0 ends the
session, spec section 5), followed by ``HMAC-SHA256(key, bytes 0..91)`` (32 bytes): 124 bytes.

`encode` refuses values a robot must never receive (non-finite, outside the FP3 joint limits,
gripper outside 0..0.08 m); `decode` checks the same, after the framing and the CRC.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import operator
import os
import stat
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import BridgeError, PacketError

MAGIC = b"SCS1"
VERSION = 1
#: the authenticated version: bytes 0..91 as version 1 (byte 7 = flags), then HMAC-SHA256
VERSION_AUTH = 2
VERSIONS = (VERSION, VERSION_AUTH)
N_JOINTS = 7
#: flags bit 0 (version 2): the sender ends its session; another may take over at once
FLAG_END_SESSION = 0x01
#: shortest shared key (bytes) a key file may hold: 256 bits, the HMAC-SHA256 block's half
MIN_KEY_BYTES = 32

_BODY = struct.Struct("<4sHBBIQQ7dd")
_CRC = struct.Struct("<I")
_HEAD = struct.Struct("<4sH")  # enough to read magic + version of a packet of any size
BODY_SIZE = _BODY.size  # 92: the bytes the CRC covers
PACKET_SIZE = BODY_SIZE + _CRC.size  # 96
MAC_SIZE = hashlib.sha256().digest_size  # 32
PACKET_SIZE_AUTH = BODY_SIZE + MAC_SIZE  # 124

#: FP3 joint position limits (rad) that spec/BRIDGE.md fixes for wire version 1: the
#: conservative set of the Franka FP3 datasheet (Franka Robotics, FP3 product manual)
#: ("Limits"). A receiver that wants tighter limits checks them itself.
SPEC_JOINT_LOWER_RAD: tuple[float, ...] = (
    -2.7437,
    -1.7837,
    -2.9007,
    -3.0421,
    -2.8065,
    0.5445,
    -3.0159,
)
SPEC_JOINT_UPPER_RAD: tuple[float, ...] = (2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159)


def _fp3_limits() -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The limits of the SDK's FP3 description when it has one, else the spec's constants.

    tests/bridge checks that the two agree, so the wire rule and the robot model cannot drift
    apart silently.
    """
    try:
        from ..robot import load_description  # type: ignore[attr-defined,unused-ignore]
    except ImportError:
        return SPEC_JOINT_LOWER_RAD, SPEC_JOINT_UPPER_RAD
    description = load_description()
    return (
        tuple(float(q) for q in description.joint_lower),
        tuple(float(q) for q in description.joint_upper),
    )


JOINT_LOWER_RAD, JOINT_UPPER_RAD = _fp3_limits()
#: Franka Hand opening width (m): each finger 0..0.04 m, coupled (Franka Hand datasheet)
GRIPPER_MIN_M = 0.0
GRIPPER_MAX_M = 0.08

_U32 = (1 << 32) - 1
_U64 = (1 << 64) - 1

#: rejection kinds `decode` reports, in the order it checks them
KIND_BAD_SIZE = "bad_size"
KIND_BAD_MAGIC = "bad_magic"
KIND_BAD_VERSION = "bad_version"
KIND_BAD_CRC = "bad_crc"
KIND_BAD_PAYLOAD = "bad_payload"
KIND_BAD_AUTH = "bad_auth"
#: kinds that mean the bytes were damaged or foreign (as opposed to well-formed but invalid)
CORRUPT_KINDS: frozenset[str] = frozenset(
    {KIND_BAD_SIZE, KIND_BAD_MAGIC, KIND_BAD_VERSION, KIND_BAD_CRC}
)


class Source(enum.IntEnum):
    """Which controller produced the targets (wire byte 6)."""

    LEARNED = 0
    BACKUP = 1
    HOLD = 2

    @classmethod
    def parse(cls, value: Source | int | str) -> Source:
        """`Source` from a member, its wire value or its name (``"learned"``, any case)."""
        if isinstance(value, Source):
            return value
        if isinstance(value, str):
            try:
                return cls[value.strip().upper()]
            except KeyError:
                pass
        else:
            try:
                return cls(int(value))
            except ValueError:
                pass
        names = ", ".join(f"{m.name.lower()!r} ({m.value})" for m in cls)
        raise PacketError(f"source={value!r} is not a bridge source; use one of {names}")

    @property
    def label(self) -> str:
        """The lower-case name the Shield uses (``"learned"``, ``"backup"``, ``"hold"``)."""
        return self.name.lower()


class WireRejection(PacketError):
    """`decode` refused a datagram; `kind` is one of the ``KIND_*`` names."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True, slots=True)
class Packet:
    """One decoded bridge command.

    Attributes:
        session_id: u32, random per sender session.
        sequence: u64, strictly increasing within a session.
        timestamp_ns: u64, the sender's `time.monotonic_ns()` when it encoded the packet.
        source: which controller acted.
        joint_targets: 7 joint position targets (rad).
        gripper_width_m: gripper opening width (m).
        version: wire format version.
    """

    session_id: int
    sequence: int
    timestamp_ns: int
    source: Source
    joint_targets: tuple[float, ...]
    gripper_width_m: float
    version: int = VERSION
    flags: int = 0

    @property
    def ends_session(self) -> bool:
        """Version 2: the sender hands the receiver over after this packet (spec section 5)."""
        return bool(self.flags & FLAG_END_SESSION)


def payload_problem(source: int, joint_targets: Sequence[float], gripper_width_m: float) -> str:
    """Why these values may not go on the wire, or ``""`` when they may."""
    if source not in (0, 1, 2):
        return f"source byte {source} is not 0 (learned), 1 (backup) or 2 (hold)"
    if len(joint_targets) != N_JOINTS:
        return f"joint_targets has {len(joint_targets)} values; the FP3 needs {N_JOINTS}"
    for i, q in enumerate(joint_targets):
        lo, hi = JOINT_LOWER_RAD[i], JOINT_UPPER_RAD[i]
        # `not lo <= q <= hi` is also true for NaN
        if not lo <= q <= hi:
            return (
                f"joint_targets[{i}]={q!r} rad is outside the FP3 limit [{lo}, {hi}] rad "
                "(or not finite); clip the command or fix the controller that produced it"
            )
    if not GRIPPER_MIN_M <= gripper_width_m <= GRIPPER_MAX_M:
        return (
            f"gripper_width_m={gripper_width_m!r} is outside [{GRIPPER_MIN_M}, {GRIPPER_MAX_M}] m "
            "(or not finite)"
        )
    return ""


def make_packet(
    *,
    session_id: int,
    sequence: int,
    timestamp_ns: int,
    source: Source | int | str,
    joint_targets: Sequence[float] | Any,
    gripper_width_m: float,
    version: int = VERSION,
    flags: int = 0,
) -> Packet:
    """A validated `Packet` from loose inputs (a numpy `(7,)` array is fine for the targets).

    Raises:
        PacketError: a value does not fit its field; the message names the field and the fix.
    """
    for name, value, top in (
        ("session_id", session_id, _U32),
        ("sequence", sequence, _U64),
        ("timestamp_ns", timestamp_ns, _U64),
    ):
        try:
            fits = 0 <= operator.index(value) <= top
        except TypeError:
            fits = False
        if not fits:
            raise PacketError(f"{name}={value!r} does not fit the wire field (an int, 0..{top})")
    src = Source.parse(source)
    try:
        targets = tuple(float(q) for q in joint_targets)
        width = float(gripper_width_m)
    except (TypeError, ValueError) as exc:
        raise PacketError(
            f"joint_targets / gripper_width_m must be numbers; got {joint_targets!r}, "
            f"{gripper_width_m!r} ({exc})"
        ) from None
    problem = payload_problem(int(src), targets, width) or _flags_problem(version, flags)
    if problem:
        raise PacketError(problem)
    return Packet(
        int(session_id), int(sequence), int(timestamp_ns), src, targets, width, version, flags
    )


def _flags_problem(version: int, flags: int) -> str:
    if version not in VERSIONS:
        return f"version={version!r}: this SDK writes versions {VERSIONS}"
    allowed = FLAG_END_SESSION if version == VERSION_AUTH else 0
    if not isinstance(flags, int) or flags & ~allowed or flags < 0:
        return (
            f"flags={flags!r} is not allowed in version {version} (version 1: 0; version 2: "
            f"0 or {FLAG_END_SESSION} = end of session)"
        )
    return ""


def load_key(path: str | Path) -> bytes:
    """The shared HMAC key from a key file: hex text (64+ hex digits = 32+ bytes), one line.

    Make one with ``python -c "import secrets; print(secrets.token_hex(32))" > bridge.key``
    and ``chmod 600 bridge.key``; copy it to the sender and the receiver only.

    Raises:
        BridgeError: the file is missing, not hex, or too short (the message names the fix).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise BridgeError(
            f"key file {str(p)!r} cannot be read ({exc}). Fix: create it with "
            '`python -c "import secrets; print(secrets.token_hex(32))" > bridge.key`'
        ) from None
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise BridgeError(
            f"key file {str(p)!r} is not hex text. Fix: one line of {2 * MIN_KEY_BYTES}+ hex "
            "digits (secrets.token_hex(32))"
        ) from None
    if len(key) < MIN_KEY_BYTES:
        raise BridgeError(
            f"key file {str(p)!r} holds {len(key)} bytes; the bridge needs at least "
            f"{MIN_KEY_BYTES}. Fix: secrets.token_hex(32)"
        )
    return key


def key_file_is_private(path: str | Path) -> bool:
    """False when group or others may read the key file (the CLI warns then)."""
    try:
        return not (os.stat(path).st_mode & (stat.S_IRWXG | stat.S_IRWXO))
    except OSError:
        return False


def mac(key: bytes, body: bytes | memoryview) -> bytes:
    """HMAC-SHA256 of the 92 body bytes under `key` (spec section 3)."""
    return hmac.new(key, bytes(body), hashlib.sha256).digest()


def encode(packet: Packet, key: bytes | None = None) -> bytes:
    """The wire bytes of `packet`: version 1 (96 bytes), or version 2 (124) under `key`.

    The packet is validated again (a `Packet` can be built by hand); its `version` must be 2
    exactly when a key is given.

    Raises:
        PacketError: a field does not fit, a value is outside the limits, or the version and
            the key do not go together.
    """
    problem = payload_problem(int(packet.source), packet.joint_targets, packet.gripper_width_m)
    problem = problem or _flags_problem(packet.version, packet.flags)
    if problem:
        raise PacketError(problem)
    if (packet.version == VERSION_AUTH) != (key is not None):
        raise PacketError(
            f"version={packet.version} with key={'set' if key is not None else 'None'}: "
            "version 2 packets need the shared key, version 1 packets carry none"
        )
    try:
        body = _BODY.pack(
            MAGIC,
            packet.version,
            int(packet.source),
            packet.flags,
            packet.session_id,
            packet.sequence,
            packet.timestamp_ns,
            *packet.joint_targets,
            packet.gripper_width_m,
        )
    except struct.error as exc:
        raise PacketError(
            f"session_id / sequence / timestamp_ns out of range for the wire ({exc})"
        ) from None
    if key is not None:
        return body + mac(key, body)
    return body + _CRC.pack(zlib.crc32(body))


def decode(data: bytes | bytearray | memoryview, key: bytes | None = None) -> Packet:
    """Parse and check one datagram (checks in the order spec/BRIDGE.md gives).

    Version 2 datagrams are checked against `key`; without a key they are refused
    (`bad_auth`). Whether a version 1 datagram is acceptable is the receiver's policy.

    Raises:
        WireRejection: with `kind` bad_size, bad_magic, bad_version, bad_crc, bad_auth or
            bad_payload.
    """
    buf = bytes(data)
    n = len(buf)
    if n < _HEAD.size:
        raise WireRejection(KIND_BAD_SIZE, f"datagram of {n} bytes is too short for a header")
    magic, version = _HEAD.unpack_from(buf)
    if magic != MAGIC:
        raise WireRejection(KIND_BAD_MAGIC, f"magic {magic!r} is not {MAGIC!r}")
    if version not in VERSIONS:
        raise WireRejection(
            KIND_BAD_VERSION, f"version {version} is unknown; this receiver speaks {VERSIONS}"
        )
    size = PACKET_SIZE if version == VERSION else PACKET_SIZE_AUTH
    if n != size:
        raise WireRejection(KIND_BAD_SIZE, f"datagram of {n} bytes; version {version} is {size}")
    body = memoryview(buf)[:BODY_SIZE]
    if version == VERSION:
        (crc,) = _CRC.unpack_from(buf, BODY_SIZE)
        if zlib.crc32(body) != crc:
            raise WireRejection(KIND_BAD_CRC, "CRC-32 mismatch")
    elif key is None:
        raise WireRejection(
            KIND_BAD_AUTH, "version 2 (authenticated) packet, but this receiver has no key"
        )
    elif not hmac.compare_digest(mac(key, body), buf[BODY_SIZE:]):
        raise WireRejection(KIND_BAD_AUTH, "HMAC-SHA256 mismatch (wrong key, or forged)")
    fields = _BODY.unpack_from(buf)
    source, flags = fields[2], fields[3]
    targets = fields[7:14]
    width = fields[14]
    if version == VERSION and flags != 0:
        raise WireRejection(KIND_BAD_PAYLOAD, f"reserved byte is {flags}, must be 0")
    problem = payload_problem(source, targets, width) or _flags_problem(version, flags)
    if problem:
        raise WireRejection(KIND_BAD_PAYLOAD, problem)
    return Packet(fields[4], fields[5], fields[6], Source(source), targets, width, version, flags)
