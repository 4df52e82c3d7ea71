"""The wire format against spec/BRIDGE.md: layout, test vector, value rules, CRC properties."""

from __future__ import annotations

import math
import re
import struct
import zlib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safechem_core.bridge import (
    CORRUPT_KINDS,
    JOINT_LOWER_RAD,
    JOINT_UPPER_RAD,
    PACKET_SIZE,
    Packet,
    ReceiverCore,
    Source,
    WireRejection,
    decode,
    encode,
    make_packet,
    wire,
)
from safechem_core.errors import PacketError, SafechemError

SPEC = (Path(__file__).resolve().parents[2] / "spec" / "BRIDGE.md").read_text(encoding="utf-8")
TYPE_FORMATS = {"char[4]": "4s", "u8": "B", "u16": "H", "u32": "I", "u64": "Q", "f64": "d"}
TYPE_FORMATS["f64[7]"] = "7d"

EXAMPLE = dict(
    session_id=0x5AFEC0DE,
    sequence=42,
    timestamp_ns=1_000_000_000,
    source="backup",
    joint_targets=[0.0, -0.5, 0.25, -2.0, 0.125, 1.5, -0.75],
    gripper_width_m=0.04,
)


def spec_layout() -> list[tuple[int, int, str, str]]:
    """(offset, size, type, field) rows of the layout table in spec/BRIDGE.md."""
    rows = re.findall(r"^\| (\d+) \| (\d+) \| (\S+) \| (\w+) \|", SPEC, flags=re.M)
    return [(int(o), int(s), t, f) for o, s, t, f in rows]


def raw_packet(**overrides: Any) -> bytes:
    """Bytes built field by field from the spec's layout table, CRC computed here."""
    values: dict[str, Any] = {
        "magic": b"SCS1",
        "version": 1,
        "source": 0,
        "reserved": 0,
        "session_id": 7,
        "sequence": 1,
        "timestamp_ns": 5,
        "joint_targets": [0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0],
        "gripper_width_m": 0.02,
    }
    values.update(overrides)
    buf = bytearray()
    for offset, size, typ, field in spec_layout():
        assert len(buf) == offset
        if field == "crc32":
            buf += struct.pack("<I", zlib.crc32(bytes(buf)))
            continue
        v = values[field]
        buf += struct.pack("<" + TYPE_FORMATS[typ], *(v if isinstance(v, list) else [v]))
        assert len(buf) == offset + size
    return bytes(buf)


def test_spec_layout_is_contiguous_and_matches_packet_size() -> None:
    rows = spec_layout()
    assert [r[3] for r in rows] == [
        "magic",
        "version",
        "source",
        "reserved",
        "session_id",
        "sequence",
        "timestamp_ns",
        "joint_targets",
        "gripper_width_m",
        "crc32",
    ]
    offset = 0
    for o, size, typ, _ in rows:
        assert o == offset
        assert struct.calcsize("<" + TYPE_FORMATS[typ]) == size
        offset += size
    assert offset == PACKET_SIZE == 96


def test_encoder_writes_each_field_where_the_spec_says() -> None:
    data = encode(make_packet(**EXAMPLE))
    got = {}
    for offset, size, typ, field in spec_layout():
        got[field] = struct.unpack_from("<" + TYPE_FORMATS[typ], data, offset)
        assert offset + size <= len(data)
    assert got["magic"] == (b"SCS1",)
    assert got["version"] == (1,)
    assert got["source"] == (1,)
    assert got["reserved"] == (0,)
    assert got["session_id"] == (0x5AFEC0DE,)
    assert got["sequence"] == (42,)
    assert got["timestamp_ns"] == (1_000_000_000,)
    assert got["joint_targets"] == tuple(EXAMPLE["joint_targets"])  # type: ignore[arg-type]
    assert got["gripper_width_m"] == (0.04,)
    assert got["crc32"] == (zlib.crc32(data[:92]),)
    assert data == raw_packet(
        source=1,
        session_id=0x5AFEC0DE,
        sequence=42,
        timestamp_ns=1_000_000_000,
        joint_targets=EXAMPLE["joint_targets"],
        gripper_width_m=0.04,
    )


def test_encoder_matches_the_spec_test_vector() -> None:
    block = SPEC[SPEC.index("### Test vector") :]
    lines = re.findall(r"^([0-9a-f]{4})  ((?:[0-9a-f]{2} ?)+)$", block, flags=re.M)[:6]
    dump = bytes.fromhex("".join(hexes for _, hexes in lines))
    assert len(dump) == 96
    assert encode(make_packet(**EXAMPLE)) == dump
    assert "0xAB176396" in block and zlib.crc32(dump[:92]) == 0xAB176396
    assert "0xCBF43926" in SPEC and zlib.crc32(b"123456789") == 0xCBF43926


def test_limits_are_the_ones_the_spec_documents() -> None:
    section = SPEC[SPEC.index("## 4. Value rules") :]
    rows = dict(re.findall(r"^\s*\| (lower|upper) \| (.+) \|$", section, flags=re.M))
    lower = tuple(float(x) for x in rows["lower"].split("|"))
    upper = tuple(float(x) for x in rows["upper"].split("|"))
    assert lower == wire.SPEC_JOINT_LOWER_RAD == JOINT_LOWER_RAD
    assert upper == wire.SPEC_JOINT_UPPER_RAD == JOINT_UPPER_RAD


def test_limits_agree_with_the_robot_description() -> None:
    try:
        from safechem_core.robot.description import load_description
    except ImportError:
        pytest.skip("safechem_core.robot.description is not part of this tree")
    d = load_description()
    assert tuple(d.joint_lower) == wire.SPEC_JOINT_LOWER_RAD
    assert tuple(d.joint_upper) == wire.SPEC_JOINT_UPPER_RAD


# -- value rules on encode ---------------------------------------------------------------------


def test_bounds_are_inclusive() -> None:
    for targets, width in ((JOINT_LOWER_RAD, 0.0), (JOINT_UPPER_RAD, 0.08)):
        p = make_packet(**{**EXAMPLE, "joint_targets": targets, "gripper_width_m": width})
        assert decode(encode(p)) == p


@pytest.mark.parametrize("joint", range(7))
@pytest.mark.parametrize("side", ["lower", "upper"])
def test_a_target_just_outside_a_limit_is_refused(joint: int, side: str) -> None:
    targets = list(EXAMPLE["joint_targets"])  # type: ignore[call-overload]
    bound = (JOINT_LOWER_RAD if side == "lower" else JOINT_UPPER_RAD)[joint]
    targets[joint] = math.nextafter(bound, -math.inf if side == "lower" else math.inf)
    with pytest.raises(PacketError, match=rf"joint_targets\[{joint}\]"):
        make_packet(**{**EXAMPLE, "joint_targets": targets})


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("joint_targets", [math.nan, 0, 0, -1, 0, 1, 0], r"joint_targets\[0\]"),
        ("joint_targets", [0, 0, 0, -1, 0, math.inf, 0], r"joint_targets\[5\]"),
        ("joint_targets", [0, 0, 0, -1, 0, 1], "has 6 values"),
        ("joint_targets", ["a"] * 7, "must be numbers"),
        ("gripper_width_m", math.nan, "gripper_width_m"),
        ("gripper_width_m", -1e-12, "gripper_width_m"),
        ("gripper_width_m", 0.0800001, "gripper_width_m"),
        ("source", "teleop", "not a bridge source"),
        ("source", 3, "not a bridge source"),
        ("session_id", 1 << 32, "session_id"),
        ("sequence", -1, "sequence"),
        ("sequence", 1.5, "sequence"),
        ("session_id", "7", "session_id"),
        ("timestamp_ns", 1 << 64, "timestamp_ns"),
    ],
)
def test_invalid_values_are_refused_on_encode(field: str, value: Any, match: str) -> None:
    with pytest.raises(PacketError, match=match) as info:
        make_packet(**{**EXAMPLE, field: value})
    assert isinstance(info.value, SafechemError)


def test_encode_revalidates_a_hand_built_packet() -> None:
    bad = Packet(1, 1, 1, Source.LEARNED, (0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0), 0.01)
    with pytest.raises(PacketError, match=r"joint_targets\[3\]"):  # joint 4 must be < -0.1518
        encode(bad)


def test_source_parses_names_values_and_members() -> None:
    assert Source.parse("Learned") is Source.LEARNED
    assert Source.parse(1) is Source.BACKUP
    assert Source.parse(Source.HOLD) is Source.HOLD
    assert [s.label for s in Source] == ["learned", "backup", "hold"]


# -- decode rejections, each kind ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("data", "kind"),
    [
        (b"", "bad_size"),
        (b"SCS1\x01", "bad_size"),
        (raw_packet()[:-1], "bad_size"),
        (raw_packet() + b"\x00", "bad_size"),
        (b"XCS1" + raw_packet()[4:], "bad_magic"),
        (raw_packet(version=3), "bad_version"),
        (raw_packet(version=3)[:50], "bad_version"),  # another version may have another size
        (raw_packet(version=2), "bad_size"),  # version 2 is 124 bytes (HMAC-SHA256)
        (raw_packet()[:92] + b"\x00\x00\x00\x00", "bad_crc"),
        (raw_packet(source=3), "bad_payload"),
        (raw_packet(reserved=1), "bad_payload"),
        (raw_packet(joint_targets=[0, 0, 0, -1, 0, math.nan, 0]), "bad_payload"),
        (raw_packet(joint_targets=[3.0, 0, 0, -1, 0, 1, 0]), "bad_payload"),
        (raw_packet(gripper_width_m=math.inf), "bad_payload"),
        (raw_packet(gripper_width_m=0.09), "bad_payload"),
    ],
)
def test_decode_names_the_rejection(data: bytes, kind: str) -> None:
    with pytest.raises(WireRejection) as info:
        decode(data)
    assert info.value.kind == kind
    core = ReceiverCore(0.1)
    verdict = core.accept(data, 0.0)
    assert verdict.kind == kind and not verdict.applied
    assert getattr(core.counters(), kind) == 1


def test_decode_reads_a_packet_built_from_the_spec() -> None:
    p = decode(raw_packet(source=2, session_id=9, sequence=3, timestamp_ns=11))
    assert (p.source, p.session_id, p.sequence, p.timestamp_ns) == (Source.HOLD, 9, 3, 11)
    assert p.joint_targets == (0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0)
    assert p.gripper_width_m == 0.02


# -- properties ---------------------------------------------------------------------------------

joint_values = st.tuples(
    *(st.floats(min_value=lo, max_value=hi) for lo, hi in zip(JOINT_LOWER_RAD, JOINT_UPPER_RAD))
)
packets = st.builds(
    Packet,
    session_id=st.integers(0, (1 << 32) - 1),
    sequence=st.integers(0, (1 << 64) - 1),
    timestamp_ns=st.integers(0, (1 << 64) - 1),
    source=st.sampled_from(list(Source)),
    joint_targets=joint_values,
    gripper_width_m=st.floats(min_value=0.0, max_value=0.08),
)


@given(packets)
def test_decode_inverts_encode(p: Packet) -> None:
    data = encode(p)
    assert len(data) == PACKET_SIZE
    back = decode(data)
    assert back == p
    # bit-exact, including the sign of zero
    assert [math.copysign(1, x) for x in back.joint_targets] == [
        math.copysign(1, x) for x in p.joint_targets
    ]


@given(packets, st.integers(0, PACKET_SIZE * 8 - 1))
def test_any_single_bit_flip_is_rejected(p: Packet, bit: int) -> None:
    data = bytearray(encode(p))
    data[bit // 8] ^= 1 << (bit % 8)
    with pytest.raises(WireRejection) as info:
        decode(bytes(data))
    assert info.value.kind in CORRUPT_KINDS


def test_every_single_bit_flip_of_one_packet_is_rejected_and_counted() -> None:
    good = encode(make_packet(**EXAMPLE))
    core = ReceiverCore(0.1)
    for bit in range(PACKET_SIZE * 8):
        data = bytearray(good)
        data[bit // 8] ^= 1 << (bit % 8)
        assert core.accept(bytes(data), 0.0).kind in CORRUPT_KINDS
    c = core.counters()
    assert c.received == PACKET_SIZE * 8 and c.applied == 0
    assert c.bad_magic == 32 and c.bad_version == 16  # bytes 0-3 and 4-5
    assert c.bad_crc == PACKET_SIZE * 8 - 48
    assert core.status(0.0).state == "waiting"


@given(packets, st.sets(st.integers(0, PACKET_SIZE * 8 - 1), min_size=2, max_size=3))
@settings(max_examples=200)
def test_two_or_three_bit_flips_are_rejected(p: Packet, bits: set[int]) -> None:
    data = bytearray(encode(p))
    for bit in bits:
        data[bit // 8] ^= 1 << (bit % 8)
    with pytest.raises(WireRejection):
        decode(bytes(data))


@given(
    st.one_of(
        st.binary(max_size=200),
        st.binary(min_size=90, max_size=90).map(lambda b: b"SCS1\x01\x00" + b),
    )
)
def test_random_bytes_never_raise_and_count_as_corrupted(data: bytes) -> None:
    core = ReceiverCore(0.1)
    verdict = core.accept(data, 1.0)
    assert verdict.kind in CORRUPT_KINDS
    c = core.counters()
    assert c.received == 1 and c.applied == 0 and c.dropped() == 1
