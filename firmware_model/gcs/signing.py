"""MAVLink 2 message signing on the ground-station links: who may command the vehicle.

With a key (``--signing-passphrase TEXT``: the key is SHA-256 of the passphrase, as MAVProxy's ``signing
setup`` and QGroundControl derive it; or ``--signing-key-file FILE``: 32 bytes, raw or as 64 hex digits) the
controller signs every frame it sends and acts on a command, a mode change, a position target, a parameter
write or mission/FTP traffic only when it comes in a frame with a valid signature and a fresh timestamp.
Telemetry keeps going to everyone, and reading (parameters, streams, time) needs no signature.

Signature check (MAVLink 2 signing): the last 13 bytes of a signed frame are link id (1), timestamp (6, units
of 10 us since 2015-01-01 UTC) and the first 6 bytes of SHA-256(key + the frame up to the signature). The
signature is verified first and only then the timestamp, so a forged frame can never move a stream's clock:
per stream (link id, system, component) a timestamp must be newer than the last one accepted (a replay is
refused), and a stream seen for the first time must be no more than a minute behind this side's clock (a
stale recording is refused). This side's clock is the wall clock (never the simulation's, which in lockstep
runs at any speed-up) and at least the newest timestamp accepted, as the MAVLink rules ask.
"""

from __future__ import annotations

import hashlib
import hmac
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

EPOCH_2015_UNIX_S = 1420070400
TICKS_PER_S = 100_000               # the timestamp's unit is 10 us
NEW_STREAM_WINDOW = 60 * TICKS_PER_S
MAX_STREAMS = 256
SIGNED_FLAG = 0x01                  # MAVLINK_IFLAG_SIGNED
SIGNATURE_LEN = 13


def signing_timestamp(unix_s: float | None = None) -> int:
    """Now (or ``unix_s``) in signing units: 10 us since 2015-01-01 00:00 UTC."""
    now = time.time() if unix_s is None else unix_s
    return max(0, int((now - EPOCH_2015_UNIX_S) * TICKS_PER_S))


@dataclass(frozen=True)
class SigningKey:
    secret: bytes

    def __post_init__(self) -> None:
        if len(self.secret) != 32:
            raise ValueError("a MAVLink signing key is 32 bytes")

    @classmethod
    def from_passphrase(cls, passphrase: str) -> SigningKey:
        if not passphrase:
            raise ValueError("--signing-passphrase must not be empty")
        return cls(hashlib.sha256(passphrase.encode("utf-8")).digest())

    @classmethod
    def from_file(cls, path: str | Path) -> SigningKey:
        raw = Path(path).read_bytes()
        text = raw.decode("ascii", "ignore").strip()
        if len(text) == 64 and all(c in "0123456789abcdefABCDEF" for c in text):
            return cls(bytes.fromhex(text))
        if len(raw) == 32:
            return cls(raw)
        raise ValueError(f"{path}: a signing key file holds 32 raw bytes or 64 hex digits")

    def __repr__(self) -> str:            # never print the secret
        return "SigningKey(<secret>)"


class Verifier:
    """Checks the signatures of incoming frames, for one vehicle (all its links)."""

    def __init__(self, key: SigningKey, clock=signing_timestamp):
        self.key = key.secret
        self.clock = clock
        self.newest = 0
        self.streams: OrderedDict[tuple[int, int, int], int] = OrderedDict()
        self.counts = {"good": 0, "unsigned": 0, "bad_signature": 0, "replayed": 0, "stale": 0}

    def now(self) -> int:
        return max(self.clock(), self.newest)

    def check(self, msgbuf: bytes | bytearray) -> str:
        """'ok', or why not: 'unsigned', 'bad signature', 'replayed' (not newer than the stream's last),
        'stale' (a new stream more than a minute behind)."""
        c = self.counts
        if len(msgbuf) < 12 + SIGNATURE_LEN or msgbuf[0] != 0xFD or not msgbuf[2] & SIGNED_FLAG:
            c["unsigned"] += 1
            return "unsigned"
        expected = hashlib.sha256(self.key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(expected, bytes(msgbuf[-6:])):
            c["bad_signature"] += 1
            return "bad signature"
        link_id = msgbuf[-13]
        timestamp = int.from_bytes(msgbuf[-12:-6], "little")
        stream = (link_id, msgbuf[5], msgbuf[6])        # link id, system id, component id
        last = self.streams.get(stream)
        if last is not None and timestamp <= last:
            c["replayed"] += 1
            return "replayed"
        if last is None and timestamp + NEW_STREAM_WINDOW < self.now():
            c["stale"] += 1
            return "stale"
        self.streams[stream] = timestamp
        self.streams.move_to_end(stream)
        if len(self.streams) > MAX_STREAMS:
            self.streams.popitem(last=False)
        self.newest = max(self.newest, timestamp)
        c["good"] += 1
        return "ok"
