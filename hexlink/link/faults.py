"""Link faults as data, and the seeded model that decides each packet's fate.

SPEC syntax (``hexlink relay --faults SPEC``, ``hexlink sitl --faults SPEC`` / ``--gcs-faults SPEC``):
comma-separated ``key=value`` items, all optional:

    loss=0.1              random loss probability per packet
    burst=P:R:H           Gilbert-Elliott burst loss: P(good -> bad), P(bad -> good) per packet, loss in bad
    delay=5ms             fixed one-way delay (ms or s suffix; a bare number is ms)
    jitter=3ms            added delay: uniform in [-J, +J] (never before the fixed delay minus J, never < 0)
    jitter_dist=normal    or 'uniform' (default); normal has standard deviation J
    reorder=0.05          probability a packet is held back an extra REORDER_EXTRA delay, so later ones pass it
    dup=0.01              probability a packet is delivered twice
    corrupt=0.001         probability one byte of a packet is flipped (the receiver's CRC check rejects it)
    rate=57600            bandwidth cap in bit/s (a radio link): packets queue behind each other
    blackout=10-11        link down from 10 s to 11 s (repeatable with ';': blackout=5-6;20-25)
    only=70               the faults strike only datagrams carrying one of these MAVLink message ids (';' between
                          several: only=70;69); every other datagram passes untouched (counted as "passed")
    seed=1                the random stream (default 0)

Times (blackouts) are the packet's simulation time when it carries one (the sim link), otherwise seconds
since the relay started. Decisions are drawn from a random generator keyed by (seed, direction, packet
time, how often that time was seen) for sim-link packets, so a lockstep flight sees the same drops in
simulation time whatever the wall clock does; other packets use one seeded stream in arrival order.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

REORDER_EXTRA_S = 0.02
MAGIC_V1, MAGIC_V2 = 0xFE, 0xFD
SIGNED = 0x01                   # MAVLink 2 incompat flag: a 13-byte signature follows the checksum


class FaultSpecError(ValueError):
    pass


@dataclass(frozen=True)
class FaultSpec:
    loss: float = 0.0
    burst: tuple[float, float, float] | None = None
    delay_s: float = 0.0
    jitter_s: float = 0.0
    jitter_dist: str = "uniform"
    reorder: float = 0.0
    dup: float = 0.0
    corrupt: float = 0.0
    rate_bps: float = 0.0
    blackouts: tuple[tuple[float, float], ...] = ()
    seed: int = 0
    only: tuple[int, ...] = ()          # message ids the faults are for (none: every datagram)

    @property
    def empty(self) -> bool:
        return self == FaultSpec(seed=self.seed)

    def describe(self) -> str:
        parts = []
        for name in ("loss", "reorder", "dup", "corrupt"):
            v = getattr(self, name)
            if v:
                parts.append(f"{name}={v:g}")
        if self.burst:
            parts.append("burst=" + ":".join(f"{v:g}" for v in self.burst))
        if self.delay_s:
            parts.append(f"delay={self.delay_s * 1e3:g}ms")
        if self.jitter_s:
            parts.append(f"jitter={self.jitter_s * 1e3:g}ms" + (",jitter_dist=normal" if self.jitter_dist == "normal"
                                                                  else ""))
        if self.rate_bps:
            parts.append(f"rate={self.rate_bps:g}")
        if self.blackouts:
            parts.append("blackout=" + ";".join(f"{a:g}-{b:g}" for a, b in self.blackouts))
        if self.only:
            parts.append("only=" + ";".join(str(i) for i in self.only))
        parts.append(f"seed={self.seed}")
        return ",".join(parts)


def _prob(key: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise FaultSpecError(f"faults: {key}={text!r} is not a number") from None
    if not (0.0 <= v <= 1.0):
        raise FaultSpecError(f"faults: {key} must be a probability in [0, 1], got {v}")
    return v


def _duration(key: str, text: str) -> float:
    t = text.strip().lower()
    scale = 1e-3
    if t.endswith("ms"):
        t = t[:-2]
    elif t.endswith("s"):
        t, scale = t[:-1], 1.0
    try:
        v = float(t) * scale
    except ValueError:
        raise FaultSpecError(f"faults: {key}={text!r} is not a duration (e.g. 5ms, 0.2s)") from None
    if not (math.isfinite(v) and 0 <= v <= 60):
        raise FaultSpecError(f"faults: {key} must be between 0 and 60 s, got {text}")
    return v


def parse_faults(text: str) -> FaultSpec:
    values: dict = {}
    for item in (text or "").split(","):
        item = item.strip()
        if not item:
            continue
        key, eq, val = item.partition("=")
        key = key.strip().lower()
        if not eq:
            raise FaultSpecError(f"faults: expected key=value, got {item!r}")
        if key in ("loss", "reorder", "dup", "corrupt"):
            values[key] = _prob(key, val)
        elif key == "burst":
            parts = val.split(":")
            if len(parts) != 3:
                raise FaultSpecError("faults: burst=P:R:H (P good->bad, R bad->good, H loss in bad)")
            values["burst"] = tuple(_prob("burst", p) for p in parts)
        elif key == "delay":
            values["delay_s"] = _duration(key, val)
        elif key == "jitter":
            values["jitter_s"] = _duration(key, val)
        elif key == "jitter_dist":
            if val not in ("uniform", "normal"):
                raise FaultSpecError("faults: jitter_dist is 'uniform' or 'normal'")
            values["jitter_dist"] = val
        elif key == "rate":
            try:
                r = float(val)
            except ValueError:
                raise FaultSpecError(f"faults: rate={val!r} is not a number of bit/s") from None
            if not (math.isfinite(r) and r > 0):
                raise FaultSpecError("faults: rate must be a positive number of bit/s")
            values["rate_bps"] = r
        elif key == "blackout":
            spans = []
            for span in val.split(";"):
                a, dash, b = span.partition("-")
                try:
                    t1, t2 = float(a), float(b)
                except ValueError:
                    raise FaultSpecError(f"faults: blackout={span!r}: expected T1-T2 in seconds") from None
                if not (dash and 0 <= t1 < t2 and math.isfinite(t2)):
                    raise FaultSpecError(f"faults: blackout={span!r}: need 0 <= T1 < T2")
                spans.append((t1, t2))
            values["blackouts"] = tuple(spans)
        elif key == "only":
            try:
                ids = tuple(int(v) for v in val.split(";"))
            except ValueError:
                raise FaultSpecError(f"faults: only={val!r}: expected message ids, e.g. only=70;69") from None
            if not all(0 <= i < 1 << 24 for i in ids):
                raise FaultSpecError("faults: only: message ids are 0 .. 16777215")
            values["only"] = ids
        elif key == "seed":
            try:
                values["seed"] = int(val)
            except ValueError:
                raise FaultSpecError(f"faults: seed={val!r} is not an integer") from None
        else:
            raise FaultSpecError(f"faults: unknown key {key!r}; known: loss, burst, delay, jitter, jitter_dist, "
                                 f"reorder, dup, corrupt, rate, blackout, only, seed")
    return FaultSpec(**values)


def message_ids(data: bytes) -> list[int]:
    """The message ids of the MAVLink frames in a datagram, read from their headers (no checksum check: a
    corrupt frame still names what it was meant to be); stops at the first byte that starts no frame."""
    ids, i, n = [], 0, len(data)
    while i + 2 <= n:
        magic, length = data[i], data[i + 1]
        if magic == MAGIC_V2 and i + 10 <= n:
            ids.append(data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16)
            i += 12 + length + (13 if data[i + 2] & SIGNED else 0)
        elif magic == MAGIC_V1 and i + 6 <= n:
            ids.append(data[i + 5])
            i += 8 + length
        else:
            break
    return ids


@dataclass
class Fate:
    copies: list[tuple[float, bytes]]     # (delay from now [s], bytes) per delivered copy; empty = dropped
    why: str = ""                         # loss | burst | blackout when dropped


class FaultModel:
    """One direction of a link."""

    def __init__(self, spec: FaultSpec, direction: int):
        self.spec = spec
        self.direction = direction
        self.stream = random.Random(spec.seed * 1000003 + direction)
        self.bad = False
        self.seen_times: dict[int, int] = {}
        self.busy_until = 0.0
        self.counts = {"packets": 0, "dropped_loss": 0, "dropped_burst": 0, "dropped_blackout": 0,
                       "duplicated": 0, "corrupted": 0, "reordered": 0, "delivered": 0, "passed": 0}
        self.only = frozenset(spec.only)

    def _rng(self, t_us: int | None) -> random.Random:
        if t_us is None:
            return self.stream
        n = self.seen_times.get(t_us, 0)
        self.seen_times[t_us] = n + 1
        if len(self.seen_times) > 4096:
            self.seen_times.clear()
        return random.Random(hash((self.spec.seed, self.direction, t_us, n)))

    def decide(self, data: bytes, now: float, t_s: float, t_us: int | None = None) -> Fate:
        """The fate of one packet arriving at wall time ``now`` with link time ``t_s``."""
        s, c = self.spec, self.counts
        c["packets"] += 1
        if self.only and self.only.isdisjoint(message_ids(data)):
            c["passed"] += 1                     # not a datagram these faults are for
            c["delivered"] += 1
            return Fate([(0.0, data)])
        rng = self._rng(t_us)
        draws = [rng.random() for _ in range(8)]
        if any(a <= t_s < b for a, b in s.blackouts):
            c["dropped_blackout"] += 1
            return Fate([], "blackout")
        if s.burst:
            p, r, h = s.burst
            self.bad = (draws[0] >= r) if self.bad else (draws[0] < p)
            if self.bad and draws[1] < h:
                c["dropped_burst"] += 1
                return Fate([], "burst")
        if draws[2] < s.loss:
            c["dropped_loss"] += 1
            return Fate([], "loss")
        if draws[3] < s.corrupt and data:
            i = int(draws[4] * len(data)) % len(data)
            buf = bytearray(data)
            buf[i] ^= 0xFF
            data = bytes(buf)
            c["corrupted"] += 1
        delay = s.delay_s
        if s.jitter_s:
            if s.jitter_dist == "normal":
                delay += rng.gauss(0.0, s.jitter_s)
            else:
                delay += (2.0 * draws[5] - 1.0) * s.jitter_s
        if draws[6] < s.reorder:
            delay += REORDER_EXTRA_S
            c["reordered"] += 1
        delay = max(0.0, delay)
        if s.rate_bps:
            start = max(now, self.busy_until)
            self.busy_until = start + len(data) * 8.0 / s.rate_bps
            delay = max(delay, self.busy_until - now)
        copies = [(delay, data)]
        if draws[7] < s.dup:
            copies.append((delay, data))
            c["duplicated"] += 1
        c["delivered"] += len(copies)
        return Fate(copies)
