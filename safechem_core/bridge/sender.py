"""The sending side of the bridge: the shield's commanded targets, over UDP, at the control rate."""

from __future__ import annotations

import secrets
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import BridgeError, PacketError
from .net import resolve, udp_socket
from .wire import (
    FLAG_END_SESSION,
    N_JOINTS,
    VERSION,
    VERSION_AUTH,
    Packet,
    Source,
    encode,
    make_packet,
)

#: what a paced step returns: (7 joint targets in rad, gripper width in m, source), or None to stop
Command = tuple[Sequence[float] | np.ndarray, float, Source | int | str]


class Pacer:
    """Waits for the ticks of a fixed-rate schedule (drift-free: ticks are absolute times).

    A tick that is already late by more than one period is skipped rather than made up, so
    the schedule resynchronises instead of bursting; `overruns` counts those.

    Args:
        rate_hz: ticks per second.
        clock: monotonic clock (s).
        sleep: sleep function (s).
    """

    def __init__(
        self,
        rate_hz: float,
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not rate_hz > 0.0:
            raise BridgeError(f"rate_hz={rate_hz} must be > 0 (paper: 50 Hz)")
        self.period_s = 1.0 / float(rate_hz)
        self._clock = clock
        self._sleep = sleep
        self._next: float | None = None
        self.overruns = 0

    def wait(self) -> float:
        """Sleep until the next tick; return how late (s) this tick was served (>= 0)."""
        now = self._clock()
        if self._next is None:
            self._next = now
        elif now - self._next > self.period_s:
            self.overruns += 1
            self._next = now
        elif now < self._next:
            self._sleep(self._next - now)
            now = self._clock()
        late = max(0.0, now - self._next)
        self._next += self.period_s
        return late


class BridgeSender:
    """Sends one bridge packet per command to a receiver over UDP (spec/BRIDGE.md).

    Each sender is one session: a random u32 `session_id` and a sequence number that starts at
    0 and increases by one per packet sent, so a restarted sender is recognised.

    Args:
        host: the receiver's address.
        port: the receiver's UDP port (1..65535).
        rate_hz: the control rate `run` paces at (paper: 50 Hz).
        session_id: fix the session id (tests); default: random.
        clock_ns: monotonic clock for the packet timestamp (ns).
        key: the shared HMAC key (`wire.load_key`): send authenticated version 2 packets.

    Raises:
        BridgeError: bad host or port.
    """

    def __init__(
        self,
        host: str,
        port: int,
        rate_hz: float = 50.0,
        *,
        session_id: int | None = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        key: bytes | None = None,
    ) -> None:
        family, self.address = resolve(host, port, bind=False)
        if not rate_hz > 0.0:
            raise BridgeError(f"rate_hz={rate_hz} must be > 0 (paper: 50 Hz)")
        self.rate_hz = float(rate_hz)
        self.session_id = secrets.randbits(32) if session_id is None else int(session_id)
        if not 0 <= self.session_id < 1 << 32:
            raise BridgeError(f"session_id={session_id} must fit a u32 (0..{(1 << 32) - 1})")
        self._clock_ns = clock_ns
        self.key = key
        self.version = VERSION if key is None else VERSION_AUTH
        self.last_command: tuple[tuple[float, ...], float, Source] | None = None
        self.next_sequence = 0
        self.sent = 0
        self.send_errors = 0
        self.last_error: OSError | None = None
        self._sock = udp_socket(family)

    def encode(
        self,
        joint_targets: Sequence[float] | np.ndarray,
        gripper_width_m: float,
        source: Source | int | str,
        flags: int = 0,
    ) -> tuple[Packet, bytes]:
        """Stamp the next sequence number and the time; validate and encode (nothing is sent).

        Raises:
            PacketError: a value is non-finite or outside the FP3 limits.
        """
        packet = make_packet(
            session_id=self.session_id,
            sequence=self.next_sequence,
            timestamp_ns=self._clock_ns(),
            source=source,
            joint_targets=joint_targets,
            gripper_width_m=gripper_width_m,
            version=self.version,
            flags=flags,
        )
        data = encode(packet, self.key)
        self.next_sequence += 1
        self.last_command = (packet.joint_targets, packet.gripper_width_m, packet.source)
        return packet, data

    def send(
        self,
        joint_targets: Sequence[float] | np.ndarray,
        gripper_width_m: float,
        source: Source | int | str,
    ) -> Packet:
        """Send one command now and return the packet that left.

        Args:
            joint_targets: `(7,)` joint position targets (rad).
            gripper_width_m: gripper opening width (m), 0..0.08.
            source: ``"learned"``, ``"backup"`` or ``"hold"`` (or a `Source`).

        Raises:
            PacketError: invalid values; nothing is sent and the sequence number is not used,
                so the receiver's timeout, not a bad command, decides what the robot does.

        A socket error (full buffer, unreachable network) does not raise: UDP is lossy anyway
        and the receiver holds; it is counted in `send_errors` and kept in `last_error`.
        """
        packet, data = self.encode(joint_targets, gripper_width_m, source)
        self._put(data)
        return packet

    def _put(self, data: bytes) -> None:
        try:
            self._sock.sendto(data, self.address)
            self.sent += 1
        except OSError as exc:
            self.send_errors += 1
            self.last_error = exc

    def release(self) -> Packet:
        """End this session explicitly: the last command again, flagged end-of-session.

        The receiver applies it and then lets another session take over at once instead of
        after its timeout (spec/BRIDGE.md section 5, "Handover"). Version 2 only: an
        unauthenticated release would let anyone hand the robot over.

        Raises:
            PacketError: no key (version 1), or nothing was sent yet.
        """
        if self.key is None:
            raise PacketError(
                "release() needs an authenticated sender (key=...): version 1 has no "
                "end-of-session flag; the receiver frees a version 1 session after its timeout"
            )
        if self.last_command is None:
            raise PacketError("release() before any command: send the targets to hold first")
        packet, data = self.encode(*self.last_command, flags=FLAG_END_SESSION)
        self._put(data)
        return packet

    def send_shield(self, action: np.ndarray | Sequence[Any], source: Any, env: int = 0) -> Packet:
        """Send env `env`'s command from a Shield step: ``send_shield(action, info)``.

        Args:
            action: `(n_envs, 8)` or `(8,)` actions: 7 joint targets (rad) + gripper width (m),
                as `safechem_core.layout` lays them out.
            source: the Shield's info (an object with a ``source`` attribute or a mapping with a
                ``"source"`` key), its per-env labels (``"learned"`` / ``"backup"`` /
                ``"hold"``), or one label for all envs.
            env: which environment drives the robot.
        """
        info: Any = None
        if isinstance(source, Mapping):
            info = _MappingInfo(source)
            source = source["source"]
        elif hasattr(source, "source"):
            info = source
            source = source.source
        a = np.asarray(action, dtype=np.float64)
        if a.ndim == 1:
            a = a[None, :]
        if a.ndim != 2 or a.shape[1] < N_JOINTS + 1:
            raise PacketError(
                f"action has shape {np.shape(action)}; expected (n_envs, 8) or (8,): "
                "7 joint targets (rad) + gripper width (m)"
            )
        if not 0 <= env < a.shape[0]:
            raise PacketError(f"env={env} is out of range for {a.shape[0]} environment(s)")
        label = source if isinstance(source, str) else source[env]
        valid = getattr(info, "command_valid", None) if info is not None else None
        if valid is not None and len(valid) > env and not bool(valid[env]):
            raise PacketError(
                f"env {env}: the Shield marked this command invalid (no plausible joint "
                "reading and no earlier command: it is the home pose, not a safe target); "
                "nothing is sent, so the receiver holds"
            )
        return self.send(a[env, :N_JOINTS], float(a[env, N_JOINTS]), label)

    def run(
        self,
        step: Callable[[int], Command | None],
        *,
        n_steps: int | None = None,
        duration_s: float | None = None,
        pacer: Pacer | None = None,
    ) -> int:
        """Call `step(tick)` once per control period and send what it returns.

        Stops when `step` returns None, after `n_steps` ticks or after `duration_s` seconds
        (at least one of them must bound the loop, or `step` must return None eventually).
        A `PacketError` from `step`'s values propagates: the loop stops and the receiver holds.

        Returns:
            the number of packets handed to the socket.
        """
        pacer = pacer or Pacer(self.rate_hz)
        start = time.monotonic()
        tick = 0
        sent_before = self.sent
        while n_steps is None or tick < n_steps:
            if duration_s is not None and time.monotonic() - start >= duration_s:
                break
            pacer.wait()
            command = step(tick)
            if command is None:
                break
            self.send(*command)
            tick += 1
        return self.sent - sent_before

    def close(self) -> None:
        """Close the socket."""
        self._sock.close()

    def __enter__(self) -> BridgeSender:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _MappingInfo:
    """`ShieldInfo.as_dict()` read like the info object (only `command_valid` is needed)."""

    def __init__(self, data: Mapping[str, Any]) -> None:
        self.command_valid = data.get("command_valid")
