"""Address resolution and socket creation shared by the sender and the receiver."""

from __future__ import annotations

import socket
from typing import Any

from ..errors import BridgeError


def resolve(host: str, port: int, *, bind: bool) -> tuple[int, tuple[Any, ...]]:
    """(address family, sockaddr) for a UDP `host`:`port`.

    Args:
        host: an IP address or a resolvable name.
        port: 1..65535 to send to; 0..65535 to bind (0: any free port).
        bind: whether the address is for `bind` (port 0 allowed) or for `sendto`.

    Raises:
        BridgeError: the port is out of range or the host does not resolve.
    """
    low = 0 if bind else 1
    if isinstance(port, bool) or not isinstance(port, int) or not low <= port <= 65535:
        raise BridgeError(
            f"port={port!r} is not a UDP port. Fix: use an integer in {low}..65535"
            + (" (0 binds any free port)" if bind else "")
        )
    if not isinstance(host, str) or not host.strip():
        raise BridgeError(f"host={host!r} is empty. Fix: use an IP address such as 127.0.0.1")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as exc:
        raise BridgeError(
            f"host={host!r} does not resolve ({exc}). Fix: use an IP address such as 127.0.0.1 "
            "or a name your resolver knows"
        ) from None
    family, _, _, _, sockaddr = infos[0]
    return int(family), tuple(sockaddr)


def udp_socket(family: int) -> socket.socket:
    """A non-blocking UDP socket of `family`."""
    sock = socket.socket(family, socket.SOCK_DGRAM)
    sock.setblocking(False)
    return sock
