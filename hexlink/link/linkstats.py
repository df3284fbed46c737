"""What a receiver can tell about a MAVLink link from the messages alone.

Per sender (system, component): messages received, lost (gaps in the 8-bit sequence number, which wraps at
255), duplicated (the same sequence number again) and out of order (a sequence number a little behind the
newest). Per link: bytes, messages per type, rejected (bad CRC or length, counted by the codec) and the
inter-arrival times of the messages a caller marks (sensor frames, answers) for jitter percentiles.

Rules for the 8-bit sequence: d = (seq - last - 1) mod 256. d = 0 is in order; d = 255 is a duplicate;
d >= 128 is a late (out-of-order) message, which also undoes one earlier counted loss; otherwise d
messages were lost. A gap of more than 127 cannot be told from reordering: losses come in bursts shorter
than that on any link worth testing.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from hexlink.link.stats import Histogram, percentiles_ms

MAX_SENDERS = 64
OTHER_SENDERS = (-1, -1)       # every sender beyond MAX_SENDERS, counted together


@dataclass
class SenderSeq:
    last: int = -1
    received: int = 0
    lost: int = 0
    duplicates: int = 0
    out_of_order: int = 0

    def observe(self, seq: int) -> None:
        self.received += 1
        if self.last < 0:
            self.last = seq
            return
        d = (seq - self.last - 1) & 0xFF
        if d == 0:
            self.last = seq
        elif d == 0xFF:
            self.duplicates += 1
        elif d >= 128:
            self.out_of_order += 1
            if self.lost > 0:
                self.lost -= 1               # it was counted lost when the newer one arrived
        else:
            self.lost += d
            self.last = seq

    @property
    def loss_fraction(self) -> float:
        n = self.received - self.duplicates + self.lost
        return self.lost / n if n > 0 else 0.0


@dataclass
class LinkStats:
    name: str = "link"
    senders: dict[tuple[int, int], SenderSeq] = field(default_factory=dict)
    per_type: dict[str, int] = field(default_factory=dict)
    bytes_in: int = 0
    rejected: int = 0
    arrivals: dict[str, Histogram] = field(default_factory=dict)
    _last_arrival: dict[str, float] = field(default_factory=dict)

    def observe(self, msgs, nbytes: int = 0) -> None:
        self.bytes_in += nbytes
        senders, per_type = self.senders, self.per_type
        for m in msgs:
            key = (m.get_srcSystem(), m.get_srcComponent())
            s = senders.get(key)
            if s is None:
                s = self._new_sender(key)
            s.observe(m.get_seq())
            kind = m.get_type()
            per_type[kind] = per_type.get(kind, 0) + 1

    def _new_sender(self, key: tuple[int, int]) -> SenderSeq:
        if len(self.senders) >= MAX_SENDERS:
            key = OTHER_SENDERS                      # forged ids cannot grow the table without bound
            s = self.senders.get(key)
            if s is not None:
                return s
        s = self.senders[key] = SenderSeq()
        return s

    def arrival(self, what: str, now: float | None = None) -> None:
        """Note the arrival time of one ``what`` (e.g. a sensor frame) for its inter-arrival percentiles."""
        now = time.monotonic() if now is None else now
        last = self._last_arrival.get(what)
        if last is not None:
            h = self.arrivals.get(what)
            if h is None:
                h = self.arrivals[what] = Histogram()
            h.add(now - last)
        self._last_arrival[what] = now

    @property
    def lost(self) -> int:
        return sum(s.lost for s in self.senders.values())

    @property
    def received(self) -> int:
        return sum(s.received for s in self.senders.values())

    def loss_fraction(self) -> float:
        lost = self.lost
        n = lost + sum(s.received - s.duplicates for s in self.senders.values())
        return lost / n if n else 0.0

    def summary(self, seconds: float | None = None) -> dict:
        out = {
            "received": self.received, "lost": self.lost, "loss_fraction": self.loss_fraction(),
            "duplicates": sum(s.duplicates for s in self.senders.values()),
            "out_of_order": sum(s.out_of_order for s in self.senders.values()),
            "rejected": self.rejected, "bytes_in": self.bytes_in,
            "senders": {f"{k[0]}:{k[1]}": vars(v) for k, v in sorted(self.senders.items())},
            "messages": dict(sorted(self.per_type.items())),
        }
        if seconds:
            out["rates_per_s"] = {k: v / seconds for k, v in sorted(self.per_type.items())}
        out["inter_arrival_ms"] = {k: percentiles_ms(v) for k, v in self.arrivals.items()}
        return out
