"""A seeded fault-injecting channel for testing the bridge: loss, duplication, reordering,
corruption. Pure (datagram in, deliveries out), so it can sit between sockets or between a
sender's bytes and `ReceiverCore.accept` directly.
"""

from __future__ import annotations

import random
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Delivery:
    """One datagram that leaves the channel.

    Attributes:
        data: the bytes delivered.
        original: the bytes that were pushed.
        corrupted: `data` was damaged (bit flips, truncation or extension); then data != original.
        copy: this is the second copy of a duplicated datagram.
        delayed: it was held back behind later datagrams.
    """

    data: bytes
    original: bytes
    corrupted: bool
    copy: bool
    delayed: bool


class LossyChannel:
    """Drops, duplicates, delays and corrupts datagrams with seeded, independent probabilities.

    Per pushed datagram: lost with probability `loss`; otherwise duplicated with probability
    `duplicate`; each copy independently corrupted with probability `corrupt` (1-3 flipped bits,
    or one in five times a truncation or extension) and held back with probability `reorder`
    behind the next 1..`max_delay` pushes.

    Args:
        loss, duplicate, reorder, corrupt: probabilities in [0, 1].
        max_delay: the most later pushes a held-back datagram waits behind.
        seed: seed of the channel's own `random.Random`.
    """

    def __init__(
        self,
        loss: float = 0.0,
        duplicate: float = 0.0,
        reorder: float = 0.0,
        corrupt: float = 0.0,
        *,
        max_delay: int = 3,
        seed: int = 0,
    ) -> None:
        for name, p in (
            ("loss", loss),
            ("duplicate", duplicate),
            ("reorder", reorder),
            ("corrupt", corrupt),
        ):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name}={p} is not a probability in [0, 1]")
        if max_delay < 1:
            raise ValueError(f"max_delay={max_delay} must be >= 1")
        self.loss, self.duplicate, self.reorder, self.corrupt = loss, duplicate, reorder, corrupt
        self.max_delay = max_delay
        self._rng = random.Random(seed)
        self._tick = 0
        self._held: list[tuple[int, int, Delivery]] = []  # (release tick, order, delivery)
        self._order = 0
        self.stats: dict[str, int] = dict.fromkeys(
            ("pushed", "lost", "duplicated", "reordered", "corrupted", "delivered"), 0
        )

    def push(self, datagram: bytes) -> list[Delivery]:
        """Send one datagram in; return what comes out now, in arrival order."""
        self._tick += 1
        self.stats["pushed"] += 1
        out: list[Delivery] = []
        rng = self._rng
        if rng.random() < self.loss:
            self.stats["lost"] += 1
        else:
            n_copies = 1
            if rng.random() < self.duplicate:
                n_copies = 2
                self.stats["duplicated"] += 1
            for k in range(n_copies):
                data, corrupted = datagram, False
                if rng.random() < self.corrupt:
                    data, corrupted = self._damage(datagram), True
                    self.stats["corrupted"] += 1
                if rng.random() < self.reorder:
                    self.stats["reordered"] += 1
                    release = self._tick + rng.randint(1, self.max_delay)
                    self._held.append(
                        (release, self._order, Delivery(data, datagram, corrupted, k > 0, True))
                    )
                    self._order += 1
                else:
                    out.append(Delivery(data, datagram, corrupted, k > 0, False))
        out.extend(self._release(self._tick))
        self.stats["delivered"] += len(out)
        return out

    def flush(self) -> list[Delivery]:
        """Everything still held back, in release order."""
        out = self._release(None)
        self.stats["delivered"] += len(out)
        return out

    def _release(self, tick: int | None) -> list[Delivery]:
        due = sorted(h for h in self._held if tick is None or h[0] <= tick)
        self._held = [h for h in self._held if not (tick is None or h[0] <= tick)]
        return [h[2] for h in due]

    def _damage(self, datagram: bytes) -> bytes:
        rng = self._rng
        if rng.random() < 0.2 or not datagram:
            if datagram and rng.random() < 0.5:
                return datagram[: rng.randrange(len(datagram))]
            return datagram + bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
        buf = bytearray(datagram)
        for bit in rng.sample(range(len(buf) * 8), k=min(len(buf) * 8, rng.randint(1, 3))):
            buf[bit // 8] ^= 1 << (bit % 8)
        return bytes(buf)
