"""Hostile datagrams for a sim link or a ground-station link, reproducible from a seed.

Fuzzers only reach a parser's inner paths with frames whose CRC is right, so most of what this makes is
well formed MAVLink 2 carrying hostile content, next to plain junk:

- ``random_bytes``: noise of any length;
- ``truncated`` / ``bit_flip`` / ``spliced``: a real sensor frame cut short, with one bit flipped, or two
  datagrams run together at a random point;
- ``foreign_system``: a real, believable frame from another system id;
- ``hostile_frame``: a frame of the link's own system id with NaN, infinite or absurd fields;
- ``absurd_answer``: SERVO_OUTPUT_RAW with any PWM and any echo, HIL_ACTUATOR_CONTROLS with NaN/inf controls;
- ``mavlink1``: a frame in MAVLink 1;
- ``unknown_id``: a MAVLink 2 frame of a message id the dialect does not have;
- ``other_message``: a valid message of another kind (heartbeat, commands, parameter writes) aimed at it.

None of them is a believable sensor frame of the link's own system id: that is indistinguishable from a
simulator, and the first sender of one is the controller's peer by design (docs/security.md).
"""

from __future__ import annotations

import argparse
import json
import math
import random
import socket
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink.link.endpoints import parse_addr
from hexlink.link.state import SensorFrame
from hexlink.link.wire import FC_COMPONENT_ID, SIM_COMPONENT_ID, Codec, encode_sensor_frame

KINDS = ("random_bytes", "truncated", "bit_flip", "spliced", "foreign_system", "hostile_frame", "absurd_answer",
         "mavlink1", "unknown_id", "other_message")
HOSTILE_FLOATS = (math.nan, math.inf, -math.inf, 1e38, -1e38, 1e20, -3e9, 7e6)
M = mavlink


class Junk:
    def __init__(self, system_id: int, seed: int = 0):
        self.rng = random.Random(seed)
        self.system_id = system_id
        self.own_sim = Codec(system_id, SIM_COMPONENT_ID)
        self.own_fc = Codec(system_id, FC_COMPONENT_ID)
        other = system_id % 254 + 1 if system_id < 255 else 1
        self.foreign = Codec(other, SIM_COMPONENT_ID)
        self.counts = dict.fromkeys(KINDS, 0)

    def _frame(self) -> SensorFrame:
        r = self.rng
        return SensorFrame(*(r.uniform(-50, 50) for _ in range(6)), *(r.uniform(-3, 3) for _ in range(3)),
                           *(r.uniform(-5, 5) for _ in range(3)))

    def _t_us(self) -> int:
        return self.rng.randrange(0, 1 << 40)

    def real_frame(self, codec: Codec | None = None) -> bytes:
        return b"".join(encode_sensor_frame(codec or self.own_sim, self._t_us(), self._frame()))

    def datagram(self, kind: str | None = None) -> bytes:
        r = self.rng
        kind = kind or r.choice(KINDS)
        self.counts[kind] += 1
        if kind == "random_bytes":
            return r.randbytes(r.randrange(0, 300))
        if kind == "truncated":
            d = self.real_frame()
            return d[:r.randrange(0, len(d))]
        if kind == "bit_flip":
            d = bytearray(self.real_frame())
            i = r.randrange(len(d))
            d[i] ^= 1 << r.randrange(8)
            return bytes(d)
        if kind == "spliced":
            a, b = self.real_frame(), self.real_frame()
            return a[:r.randrange(len(a))] + b[r.randrange(len(b)):]
        if kind == "foreign_system":
            return self.real_frame(self.foreign)
        if kind == "hostile_frame":
            f = list(self._frame())
            for i in r.sample(range(12), r.randrange(1, 13)):
                f[i] = r.choice(HOSTILE_FLOATS)
            return b"".join(encode_sensor_frame(self.own_sim, self._t_us(), f))
        if kind == "absurd_answer":
            if r.random() < 0.5:
                msg = M.MAVLink_servo_output_raw_message(r.randrange(1 << 32), r.randrange(256),
                                                         *(r.randrange(65536) for _ in range(16)))
                return self.own_fc.pack(msg)
            controls = [r.choice(HOSTILE_FLOATS + (r.uniform(-5, 5),)) for _ in range(16)]
            return self.own_fc.pack(M.MAVLink_hil_actuator_controls_message(r.randrange(1 << 62), controls, 0, 0))
        if kind == "mavlink1":
            f = self._frame()
            msg = M.MAVLink_attitude_message(r.randrange(1 << 32), f.roll, f.pitch, f.yaw, f.p, f.q, f.r)
            return msg.pack(self.own_sim.mav, force_mavlink1=True)
        if kind == "unknown_id":
            payload = r.randbytes(r.randrange(1, 60))
            msg_id = r.choice((8999, 65000, 0xFFFFFF, 12345))
            header = bytes([0xFD, len(payload), 0, 0, r.randrange(256), self.system_id, SIM_COMPONENT_ID,
                            msg_id & 0xFF, (msg_id >> 8) & 0xFF, msg_id >> 16])
            return header + payload + r.randbytes(2)
        msg = r.choice((
            M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
            M.MAVLink_command_long_message(self.system_id, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196,
                                           math.nan, 0, 0, 0, 0),
            M.MAVLink_command_long_message(self.system_id, 1, r.randrange(65536), 0,
                                           *(r.choice(HOSTILE_FLOATS) for _ in range(7))),
            M.MAVLink_param_set_message(self.system_id, 1, b"SMC_Z_KD", math.inf, 9),
            M.MAVLink_set_mode_message(self.system_id, 1, r.randrange(1 << 32)),
            M.MAVLink_statustext_message(2, r.randbytes(50), 0, 0),
        ))
        return (self.foreign if r.random() < 0.5 else self.own_fc).pack(msg)

    def batch(self, n: int) -> list[bytes]:
        return [self.datagram() for _ in range(n)]


def spray(targets: list[tuple[str, int]], rate_hz: float, seconds: float, system_id: int, seed: int = 0,
          tcp: list[tuple[str, int]] = ()) -> dict:
    """Send junk datagrams round-robin to ``targets`` at ``rate_hz`` in all for ``seconds``, and the same junk as
    a byte stream to each TCP address in ``tcp``; returns what was sent."""
    junk = Junk(system_id, seed)
    pool = junk.batch(4096)
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    streams = []
    for addr in tcp:
        s = socket.create_connection(addr, timeout=5)
        s.setblocking(False)
        streams.append(s)
    sent = errors = streamed = 0
    t0 = time.monotonic()
    batch = max(1, int(rate_hz / 200))                # pace in 5 ms batches
    while time.monotonic() - t0 < seconds:
        for _ in range(batch):
            data = pool[sent % len(pool)]
            try:
                udp.sendto(data, targets[sent % len(targets)])
            except OSError:
                errors += 1
            sent += 1
        for s in streams:
            try:
                streamed += s.send(pool[sent % len(pool)])
            except (BlockingIOError, OSError):
                pass
        lag = sent / rate_hz - (time.monotonic() - t0)
        if lag > 0:
            time.sleep(lag)
    udp.close()
    for s in streams:
        s.close()
    return {"datagrams": sent, "send_errors": errors, "tcp_bytes": streamed, "seconds": time.monotonic() - t0,
            "kinds": junk.counts}


def main(argv: list[str] | None = None) -> int:

    p = argparse.ArgumentParser(prog="python -m hexlink.testing.junk",
                                description="Spray hostile datagrams at MAVLink endpoints (loopback testing).")
    p.add_argument("--target", action="append", default=[], metavar="HOST:PORT", help="a UDP endpoint (repeatable)")
    p.add_argument("--tcp", action="append", default=[], metavar="HOST:PORT", help="a TCP server to stream junk to")
    p.add_argument("--rate", type=float, default=5000.0, help="datagrams per second in all")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--system", type=int, default=1, help="the system id the junk imitates")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    targets = [parse_addr(t) for t in args.target]
    if not all(t[0].startswith("127.") for t in targets + [parse_addr(t) for t in args.tcp]):
        p.error("loopback addresses only")
    print(json.dumps(spray(targets, args.rate, args.seconds, args.system, args.seed,
                           [parse_addr(t) for t in args.tcp])), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
