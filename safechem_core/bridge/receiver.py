"""The reference receiver: a UDP socket loop around `ReceiverCore` (spec/BRIDGE.md).

It sleeps in `select` until a datagram arrives or the hold deadline comes, whichever is first,
so it never spins, and it notices the hold at the deadline even when nothing arrives.
"""

from __future__ import annotations

import errno
import ipaddress
import logging
import select
import time
from collections.abc import Callable

from ..errors import BridgeError
from .config import BridgeCounters
from .net import resolve, udp_socket
from .state import ReceiverCore, ReceiverStatus, Verdict

#: larger than any bridge packet: a longer datagram is truncated to this and counted bad_size
MAX_DATAGRAM = 2048
#: the longest the loop sleeps with no deadline pending (s); keeps `duration_s` responsive
IDLE_WAIT_S = 0.5
#: datagrams read per wake-up before the deadline is checked again
DRAIN_LIMIT = 256

log = logging.getLogger("safechem.bridge")


def all_interfaces(host: str) -> bool:
    """True when binding `host` listens on every interface (0.0.0.0, ::, or empty)."""
    if not host.strip():
        return True
    try:
        return ipaddress.ip_address(host.strip().strip("[]")).is_unspecified
    except ValueError:
        return False


class BridgeReceiver:
    """Binds a UDP port and feeds every datagram to a `ReceiverCore`.

    Args:
        host: local address to bind (``"127.0.0.1"`` for loopback).
        port: UDP port, 0 for any free port (see `address` for the one bound).
        timeout_s: hold the last safe targets after this long without a valid packet (s).
        retired_sessions: how many earlier session ids are refused (spec: "Sessions").
        key: the shared HMAC key (`wire.load_key`): demand authenticated version 2 packets.
        allow_v1: with a key, accept unauthenticated version 1 packets too (migration only).
        rate_hz: the sender's nominal rate (bounds the sequence advance).
        clock: monotonic clock (s).

    Raises:
        BridgeError: bad host or port, or the address cannot be bound (in use, not local).
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        timeout_s: float = 0.1,
        *,
        retired_sessions: int = 4096,
        key: bytes | None = None,
        allow_v1: bool = False,
        rate_hz: float = 50.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not timeout_s > 0.0:
            raise BridgeError(f"timeout_s={timeout_s} must be > 0 s (default 0.1)")
        family, sockaddr = resolve(host, port, bind=True)
        self.core = ReceiverCore(
            timeout_s,
            retired_sessions=retired_sessions,
            key=key,
            allow_v1=allow_v1,
            rate_hz=rate_hz,
        )
        self._clock = clock
        self._sock = udp_socket(family)
        try:
            self._sock.bind(sockaddr)
        except OSError as exc:
            self._sock.close()
            raise BridgeError(_bind_message(host, port, exc)) from None
        self.address: tuple[str, int] = self._sock.getsockname()[:2]
        #: the receiver listens on every interface: anyone on any network can reach it
        self.all_interfaces = all_interfaces(host)
        if self.all_interfaces:
            log.warning(
                "bridge receiver bound to %s: it listens on ALL interfaces; bind the interface "
                "of the robot network instead (spec/BRIDGE.md section 8)",
                host,
            )

    def poll(self, max_wait_s: float) -> list[Verdict]:
        """Wait up to `max_wait_s` (s) for datagrams, judge them, and check the hold timer.

        Returns every verdict of this call in order (applied packets, drops, a ``"hold"``);
        returns early at the hold deadline if that comes first.
        """
        now = self._clock()
        wait = max(0.0, max_wait_s)
        deadline = self.core.deadline_s
        if deadline is not None:
            wait = min(wait, max(0.0, deadline - now))
        readable, _, _ = select.select([self._sock], [], [], wait)
        verdicts: list[Verdict] = []
        if readable:
            for _ in range(DRAIN_LIMIT):
                try:
                    data = self._sock.recv(MAX_DATAGRAM)
                except (BlockingIOError, InterruptedError):
                    break
                except ConnectionRefusedError:
                    continue  # ICMP echo of our own earlier traffic; not a datagram
                verdict = self.core.accept(data, self._clock())
                verdicts.extend(self.core.take_events())  # a hold that began before it
                verdicts.append(verdict)
        hold = self.core.check(self._clock())
        if hold is not None:
            verdicts.append(hold)
        return verdicts

    def run(
        self,
        duration_s: float | None = None,
        on_verdict: Callable[[Verdict], None] | None = None,
        until: Callable[[Verdict], bool] | None = None,
    ) -> BridgeCounters:
        """Serve until `duration_s` has passed (None: until interrupted) or `until` is true.

        Args:
            duration_s: how long to listen (s).
            on_verdict: called with every verdict as it happens.
            until: stop after the first verdict for which this returns True.

        Returns:
            the counters at the end.
        """
        end = None if duration_s is None else self._clock() + duration_s
        while True:
            wait = IDLE_WAIT_S if end is None else end - self._clock()
            if wait <= 0.0:
                break
            for verdict in self.poll(min(wait, IDLE_WAIT_S)):
                if on_verdict is not None:
                    on_verdict(verdict)
                if until is not None and until(verdict):
                    return self.core.counters()
        return self.core.counters()

    def status(self) -> ReceiverStatus:
        """The receiver's state now."""
        return self.core.status(self._clock())

    def counters(self) -> BridgeCounters:
        """A snapshot of the counters."""
        return self.core.counters()

    def close(self) -> None:
        """Close the socket."""
        self._sock.close()

    def __enter__(self) -> BridgeReceiver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _bind_message(host: str, port: int, exc: OSError) -> str:
    if exc.errno == errno.EADDRINUSE:
        why = "the address is in use (another receiver, or any UDP socket, has it)"
        fix = "stop that process or choose another --port"
    elif exc.errno == errno.EADDRNOTAVAIL:
        why = "that address is not one of this machine's"
        fix = "bind 127.0.0.1, 0.0.0.0 or an address of a local interface"
    elif exc.errno == errno.EACCES:
        why = "permission denied"
        fix = "use a port above 1023 or run with the needed privileges"
    else:
        why = exc.strerror or str(exc)
        fix = "check --host and --port"
    return f"cannot bind UDP {host}:{port}: {why} ([Errno {exc.errno}]). Fix: {fix}."
