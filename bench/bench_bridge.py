"""Bridge benchmark: encode/decode/accept throughput and loopback latency (127.0.0.1 only).

    python bench/bench_bridge.py [--n 50000] [--pings 5000]

Prints each figure next to a reference: the 20 ms control period of the method (how many times
over the bridge could keep up) and a naive JSON encoding of the same command (how the fixed
binary layout compares).
"""

from __future__ import annotations

import argparse
import json
import select
import socket
import time
import zlib
from collections.abc import Callable

import numpy as np

from safechem_core.bridge import (
    BridgeReceiver,
    BridgeSender,
    Packet,
    ReceiverCore,
    decode,
    encode,
    make_packet,
)
from safechem_core.layout import CONTROL_DT_S

Q = (0.1, -0.2, 0.3, -1.5, 0.0, 1.6, 0.4)


def per_call_s(fn: Callable[[int], object], n: int) -> float:
    """Best of 3 runs of n calls, seconds per call."""
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for i in range(n):
            fn(i)
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def packet(i: int) -> Packet:
    return make_packet(
        session_id=1,
        sequence=i,
        timestamp_ns=i,
        source="learned",
        joint_targets=Q,
        gripper_width_m=0.04,
    )


def json_encode(i: int) -> bytes:
    record = {"v": 1, "session": 1, "seq": i, "t": i, "src": 0, "q": Q, "w": 0.04}
    body = json.dumps(record).encode()
    return body + zlib.crc32(body).to_bytes(4, "little")


def raw_udp_latency_us(n: int) -> np.ndarray:
    """Reference: the same 96 bytes over a bare UDP socket pair, no bridge code (us)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            data = bytes(96)
            out = np.empty(n)
            for i in range(n):
                t0 = time.monotonic_ns()
                tx.sendto(data, rx.getsockname())
                select.select([rx], [], [], 1.0)
                rx.recv(2048)
                out[i] = (time.monotonic_ns() - t0) / 1e3
            return out


def poll_latency_us(n: int) -> np.ndarray:
    """`BridgeSender.send` (stamp, validate, encode, send) -> `BridgeReceiver.poll` (select,
    recv, decode, accept, hold check), one packet at a time (us)."""
    with BridgeReceiver("127.0.0.1", 0, timeout_s=1.0) as rx:
        with BridgeSender("127.0.0.1", rx.address[1]) as tx:
            out = np.empty(n)
            for i in range(n):
                p = tx.send(Q, 0.04, "learned")
                verdicts = rx.poll(1.0)
                assert verdicts and verdicts[-1].applied
                out[i] = (time.monotonic_ns() - p.timestamp_ns) / 1e3
            return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=50_000, help="calls per throughput run")
    parser.add_argument("--pings", type=int, default=5_000, help="loopback round trips")
    args = parser.parse_args()
    n = args.n

    wire = encode(packet(0))
    wire_json = json_encode(0)
    p0 = packet(0)
    core = ReceiverCore(1.0)
    datagrams = [encode(packet(i)) for i in range(n)]

    rows = [
        ("make_packet + encode (sender path)", per_call_s(lambda i: encode(packet(i)), n)),
        ("encode (validated Packet)", per_call_s(lambda i: encode(p0), n)),
        ("decode", per_call_s(lambda i: decode(wire), n)),
        ("ReceiverCore.accept", per_call_s(lambda i: core.accept(datagrams[i], 0.0), n)),
        ("json encode + crc (reference)", per_call_s(json_encode, n)),
        ("json decode (reference)", per_call_s(lambda i: json.loads(wire_json[:-4]), n)),
    ]
    period = CONTROL_DT_S
    print(f"packet: {len(wire)} bytes (json reference: {len(wire_json)} bytes)")
    print(f"{'operation':40s} {'us/call':>9s} {'calls/s':>12s} {'x 50 Hz budget':>16s}")
    for name, s in rows:
        print(f"{name:40s} {s * 1e6:9.2f} {1 / s:12,.0f} {period / s:16,.0f}")
    enc, dec = rows[0][1], rows[2][1]
    print(
        f"binary vs json: encode {rows[4][1] / enc:.2f}x faster, decode "
        f"{rows[5][1] / dec:.2f}x faster, {len(wire_json) / len(wire):.2f}x smaller"
    )

    for name, lat in (
        ("raw UDP sendto->recv (reference)", raw_udp_latency_us(args.pings)),
        ("BridgeSender.send->BridgeReceiver.poll", poll_latency_us(args.pings)),
    ):
        p50, p99 = np.percentile(lat, [50, 99])
        print(
            f"{name:40s} p50 {p50:7.1f} us  p99 {p99:7.1f} us  max {lat.max():8.1f} us  "
            f"(p99 = {p99 / (period * 1e6) * 100:.2f} % of the 20 ms period)"
        )


if __name__ == "__main__":
    main()
