"""The real-robot bridge: the shield's joint targets over UDP to a robot-side node.

The wire format is spec/BRIDGE.md (mirrored by `wire`); `BridgeSender` sends at the control
rate; `BridgeReceiver` is the reference receiver (its rules live in the socket-free
`ReceiverCore`); `LossyChannel` injects faults for tests.
"""

from __future__ import annotations

from .config import DROP_KINDS, BridgeConfig, BridgeCounters
from .lossy import Delivery, LossyChannel
from .receiver import BridgeReceiver, all_interfaces
from .sender import BridgeSender, Pacer
from .state import ReceiverCore, ReceiverStatus, Verdict
from .wire import (
    CORRUPT_KINDS,
    FLAG_END_SESSION,
    JOINT_LOWER_RAD,
    JOINT_UPPER_RAD,
    MAGIC,
    PACKET_SIZE,
    PACKET_SIZE_AUTH,
    VERSION,
    VERSION_AUTH,
    Packet,
    Source,
    WireRejection,
    decode,
    encode,
    load_key,
    make_packet,
)

__all__ = [
    "CORRUPT_KINDS",
    "DROP_KINDS",
    "FLAG_END_SESSION",
    "JOINT_LOWER_RAD",
    "JOINT_UPPER_RAD",
    "MAGIC",
    "PACKET_SIZE",
    "PACKET_SIZE_AUTH",
    "VERSION",
    "VERSION_AUTH",
    "BridgeConfig",
    "BridgeCounters",
    "BridgeReceiver",
    "BridgeSender",
    "Delivery",
    "LossyChannel",
    "Pacer",
    "Packet",
    "ReceiverCore",
    "ReceiverStatus",
    "Source",
    "Verdict",
    "WireRejection",
    "all_interfaces",
    "decode",
    "encode",
    "load_key",
    "make_packet",
]
