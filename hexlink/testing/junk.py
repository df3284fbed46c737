"""Hostile datagrams for a sim link or a ground-station link, reproducible from a seed.

Fuzzers only reach a parser's inner paths with frames whose CRC is right, so most of what this makes is
well formed MAVLink 2 carrying hostile content, next to plain junk. ``KINDS``, none of them a believable frame of
the link's own system id:

- ``random_bytes``: noise of any length;
- ``truncated`` / ``bit_flip`` / ``spliced``: a real sensor frame cut short, with one bit flipped, or two
  datagrams run together at a random point;
- ``foreign_system``: a real, believable frame from another system id;
- ``hostile_frame``: a frame of the link's own system id with NaN, infinite or absurd fields;
- ``absurd_answer``: SERVO_OUTPUT_RAW with any PWM and any echo, HIL_ACTUATOR_CONTROLS with NaN/inf controls;
- ``mavlink1``: a frame in MAVLink 1;
- ``unknown_id``: a MAVLink 2 frame of a message id the dialect does not have;
- ``other_message``: a valid message of another kind (heartbeat, commands, parameter writes) aimed at it.

``BELIEVABLE_KINDS``, what only the peer lock keeps out (sent from an address that is not the link's peer):
``own_frame`` (a believable sensor frame of the link's own system id), ``foreign_component_frame`` (the same from
another component), ``own_answer``, ``foreign_system_answer``, ``foreign_component_answer`` (valid motor answers
echoing any time). ``COMMAND_KINDS``, what only signing keeps out: ``unsigned_command`` and
``wrongly_signed_command``, valid commands, mode changes and parameter writes, unsigned or signed with another key.

From the peer's own address (``spray``'s ``spoof``, a forged UDP source) only what the receiver must refuse
even from its peer is sent: ``KINDS``, their damaged copies made from another system's frames, and, once the
flight's simulation time is known (read from the vehicle's telemetry), ``TIMED_KINDS``: ``stale_answer`` (an
older frame's time), ``future_answer`` (a time seconds ahead), ``duplicated_answer`` (a stale answer twice) and
``foreign_system_answer_now`` (another system's answer to about the frame the simulator is waiting for). With
the time known, every fourth datagram from the sprayer's own address is ``own_answer_now``: the pair's own answer
to about that frame, which only the simulator's peer lock refuses.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import select
import signal
import socket
import struct
import threading
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink.link.endpoints import parse_addr
from hexlink.link.rates import load_rates
from hexlink.link.state import SensorFrame
from hexlink.link.wire import FC_COMPONENT_ID, SIM_COMPONENT_ID, Codec, encode_sensor_frame, frame_time_us

KINDS = ("random_bytes", "truncated", "bit_flip", "spliced", "foreign_system", "hostile_frame", "absurd_answer",
         "mavlink1", "unknown_id", "other_message")
BELIEVABLE_KINDS = ("own_frame", "foreign_component_frame", "own_answer", "foreign_system_answer",
                    "foreign_component_answer")
COMMAND_KINDS = ("unsigned_command", "wrongly_signed_command")
TIMED_KINDS = ("stale_answer", "future_answer", "duplicated_answer", "foreign_system_answer_now")
OWN_ANSWER_NOW = "own_answer_now"  # from the sprayer's own address: only the simulator's peer lock refuses it
HOSTILE_FLOATS = (math.nan, math.inf, -math.inf, 1e38, -1e38, 1e20, -3e9, 7e6)
YAW = 8                           # SensorFrame's yaw field
OTHER_COMPONENT = 42
WRONG_KEY = bytes(range(32))
# Timed answers, in controller ticks from the frame the telemetry last showed (the simulator is at it or after it):
STALE_TICKS = (1, 400)            # behind it: always older than the frame the simulator waits for
FUTURE_TICKS = (800, 1600)        # 2-4 s ahead at 400 Hz: far beyond the telemetry's lag of about 0.1 s
NOW_TICKS = (0, 80)               # 0-0.2 s ahead: where the simulator's current frame is
CLOCK_FRESH_S = 0.25              # telemetry older than this (the sprayer was held up): no timed answers
M = mavlink


class Junk:
    def __init__(self, system_id: int, seed: int = 0, rate_hz: float | None = None):
        self.rng = random.Random(seed)
        self.system_id = system_id
        self.own_sim = Codec(system_id, SIM_COMPONENT_ID)
        self.own_fc = Codec(system_id, FC_COMPONENT_ID)
        other = system_id % 254 + 1 if system_id < 255 else 1
        self.foreign = Codec(other, SIM_COMPONENT_ID)
        self.foreign_fc = Codec(other, FC_COMPONENT_ID)
        self.other_sim = Codec(system_id, OTHER_COMPONENT)
        self.other_fc = Codec(system_id, OTHER_COMPONENT)
        self.wrong_key = Codec(other, 190)
        self.wrong_key.sign_outgoing(WRONG_KEY, 0, lambda: 0)
        self.rate_hz = rate_hz or load_rates().controller_hz
        self.counts = dict.fromkeys(KINDS + BELIEVABLE_KINDS + COMMAND_KINDS + TIMED_KINDS + (OWN_ANSWER_NOW,), 0)

    def _frame(self) -> SensorFrame:
        r = self.rng
        return SensorFrame(*(r.uniform(-50, 50) for _ in range(6)), *(r.uniform(-3, 3) for _ in range(3)),
                           *(r.uniform(-5, 5) for _ in range(3)))

    def _t_us(self) -> int:
        return self.rng.randrange(0, 1 << 40)

    def real_frame(self, codec: Codec | None = None) -> bytes:
        return b"".join(encode_sensor_frame(codec or self.own_sim, self._t_us(), self._frame()))

    def answer(self, codec: Codec, echo_us: int) -> bytes:
        """A valid motor answer to the frame of ``echo_us``: six PWMs in 1000..2000 us, as SERVO_OUTPUT_RAW (its
        echo modulo 2**32) or HIL_ACTUATOR_CONTROLS (exact)."""
        r = self.rng
        if r.random() < 0.5:
            pwm = [r.randrange(1000, 2001) for _ in range(6)] + [0] * 10
            return codec.pack(M.MAVLink_servo_output_raw_message(echo_us & 0xFFFFFFFF, 0, *pwm))
        controls = [r.random() for _ in range(6)] + [0.0] * 10
        return codec.pack(M.MAVLink_hil_actuator_controls_message(echo_us, controls, 0, 0))

    def datagram(self, kind: str | None = None, peer_safe: bool = False) -> bytes:
        """One datagram of ``kind`` (any of ``KINDS`` by default). ``peer_safe``: damaged copies are made from
        another system's frames, so no part of one can be a frame of the link's own system."""
        r = self.rng
        kind = kind or r.choice(KINDS)
        self.counts[kind] += 1
        source = self.foreign if peer_safe else None
        if kind == "random_bytes":
            return r.randbytes(r.randrange(0, 300))
        if kind == "truncated":
            d = self.real_frame(source)
            return d[:r.randrange(0, len(d))]
        if kind == "bit_flip":
            d = bytearray(self.real_frame(source))
            i = r.randrange(len(d))
            d[i] ^= 1 << r.randrange(8)
            return bytes(d)
        if kind == "spliced":
            a, b = self.real_frame(source), self.real_frame(source)
            return a[:r.randrange(len(a))] + b[r.randrange(len(b)):]
        if kind == "foreign_system":
            return self.real_frame(self.foreign)
        if kind == "hostile_frame":
            f = list(self._frame())
            fields = r.sample(range(12), r.randrange(1, 13))
            if fields == [YAW]:                  # a finite yaw alone is wrapped into range on the wire: believable
                fields.append(r.choice([i for i in range(12) if i != YAW]))
            for i in fields:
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
        if kind == "own_frame":
            return self.real_frame(self.own_sim)
        if kind == "foreign_component_frame":
            return self.real_frame(self.other_sim)
        if kind in ("own_answer", "foreign_system_answer", "foreign_component_answer"):
            codec = {"own_answer": self.own_fc, "foreign_system_answer": self.foreign_fc,
                     "foreign_component_answer": self.other_fc}[kind]
            return self.answer(codec, self._t_us())
        if kind in COMMAND_KINDS:
            codec = self.foreign if kind == "unsigned_command" else self.wrong_key
            return codec.pack(self._command())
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

    def _command(self):
        """A command the vehicle would obey from an authorised ground station: valid values, for this system."""
        r, sysid = self.rng, self.system_id
        return r.choice((
            M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
            M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0),
            M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, r.uniform(1, 20)),
            M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0),
            M.MAVLink_set_mode_message(sysid, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, r.choice((0, 2, 4, 5, 6, 9))),
            M.MAVLink_param_set_message(sysid, 1, b"LAND_SPEED", r.uniform(10, 200), 9),
            M.MAVLink_param_set_message(sysid, 1, b"SMC_Z_KD", r.uniform(0.5, 2.0), 9),
        ))

    def timed(self, kind: str, tick: int) -> list[bytes]:
        """Datagrams of a ``TIMED_KINDS`` kind for a flight whose telemetry last showed controller tick ``tick``."""
        r = self.rng
        self.counts[kind] += 1
        if kind in ("foreign_system_answer_now", OWN_ANSWER_NOW):
            codec = self.foreign_fc if kind == "foreign_system_answer_now" else self.own_fc
            return [self.answer(codec, frame_time_us(tick + r.randint(*NOW_TICKS), self.rate_hz))]
        if kind == "future_answer":
            return [self.answer(self.own_fc, frame_time_us(tick + r.randint(*FUTURE_TICKS), self.rate_hz))]
        stale = self.answer(self.own_fc, frame_time_us(max(0, tick - r.randint(*STALE_TICKS)), self.rate_hz))
        return [stale, stale] if kind == "duplicated_answer" else [stale]

    def batch(self, n: int, kinds: tuple[str, ...] = KINDS, peer_safe: bool = False) -> list[bytes]:
        return [self.datagram(self.rng.choice(kinds), peer_safe) for _ in range(n)]


class SimClock:
    """The flight's simulation time, read from the vehicle's telemetry (its ``time_boot_ms`` is the time of the
    sensor frame last used) on a UDP address the vehicle sends it to."""

    def __init__(self, addr: tuple[str, int]):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(addr)
        self.sock.setblocking(False)
        self.codec = Codec(255, 190)
        self.ms: int | None = None
        self.read_at = -math.inf
        self.readings = 0

    def poll(self) -> None:
        while True:
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, OSError):
                return
            for m in self.codec.parse(data):
                if m.get_type() in ("ATTITUDE", "GLOBAL_POSITION_INT") and m.get_srcComponent() == FC_COMPONENT_ID:
                    self.ms = m.time_boot_ms if self.ms is None else max(self.ms, m.time_boot_ms)
                    self.read_at = time.monotonic()
                    self.readings += 1

    def tick(self, rate_hz: float) -> int | None:
        """The controller tick the telemetry last showed, while that reading is fresh; else None."""
        if self.ms is None or time.monotonic() - self.read_at > CLOCK_FRESH_S:
            return None
        return int(self.ms * rate_hz // 1000)

    def close(self) -> None:
        self.sock.close()


class Spoofer:
    """UDP datagrams with a forged source address (a raw socket: needs CAP_NET_RAW, as root has)."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_RAW, socket.IPPROTO_RAW)   # IP header ours

    def send(self, payload: bytes, src: tuple[str, int], dst: tuple[str, int]) -> None:
        udp_len = 8 + len(payload)
        # Linux fills in the total length, the IP checksum and the packet id; a UDP checksum of 0 is "none"
        ip = struct.pack("!BBHHHBBH4s4s", 0x45, 0, 20 + udp_len, 0, 0, 64, socket.IPPROTO_UDP, 0,
                         socket.inet_aton(src[0]), socket.inet_aton(dst[0]))
        self.sock.sendto(ip + struct.pack("!HHHH", src[1], dst[1], udp_len, 0) + payload, (dst[0], 0))

    def close(self) -> None:
        self.sock.close()


def spray(targets: list[tuple[str, int]], rate_hz: float, seconds: float, system_id: int, seed: int = 0,
          tcp: list[tuple[str, int]] = (), spoof: list[tuple[tuple[str, int], tuple[str, int]]] = (),
          spoof_rate_hz: float = 0.0, clock: tuple[str, int] | None = None, commands: bool = False,
          stop: threading.Event | None = None) -> dict:
    """Send junk datagrams round-robin to ``targets`` at ``rate_hz`` in all for ``seconds``, and the same junk as
    a byte stream to each TCP address in ``tcp``: ``KINDS``, ``BELIEVABLE_KINDS`` and (``commands``)
    ``COMMAND_KINDS``. To each ``(source, target)`` of ``spoof``, at ``spoof_rate_hz`` in all, datagrams that seem
    to come from ``source``: peer-safe ``KINDS`` and, while ``clock`` (the UDP address the vehicle's telemetry
    goes to) shows the flight's time, ``TIMED_KINDS`` (and every fourth datagram to ``targets`` is then
    ``own_answer_now``). Ends early once ``stop`` is set. Returns what was sent."""
    junk = Junk(system_id, seed)
    pool = junk.batch(4096, KINDS + BELIEVABLE_KINDS + (COMMAND_KINDS if commands else ()))
    peer_pool = junk.batch(1024, KINDS, peer_safe=True) if spoof else []
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    spoofer = Spoofer() if spoof else None
    sim_clock = SimClock(clock) if clock else None
    streams = []
    for addr in tcp:
        s = socket.create_connection(addr, timeout=5)
        s.setblocking(False)
        streams.append(s)
    sent = errors = streamed = spoofed = spoof_errors = 0
    t0 = time.monotonic()
    batch = max(1, int(rate_hz / 200))                # pace in 5 ms batches
    spoof_batch = int(spoof_rate_hz / 200) if spoof else 0
    while time.monotonic() - t0 < seconds and not (stop is not None and stop.is_set()):
        if sim_clock is not None:
            sim_clock.poll()
        tick = sim_clock.tick(junk.rate_hz) if sim_clock is not None else None
        for _ in range(batch if targets else 0):
            data = pool[sent % len(pool)]
            if tick is not None and sent % 4 == 0:
                data = junk.timed(OWN_ANSWER_NOW, tick)[0]
            try:
                udp.sendto(data, targets[sent % len(targets)])
            except OSError:
                errors += 1
            sent += 1
        for i in range(spoof_batch):
            src, dst = spoof[(spoofed + i) % len(spoof)]
            if tick is not None and junk.rng.random() < 0.5:
                datagrams = junk.timed(junk.rng.choice(TIMED_KINDS), tick)
            else:
                datagrams = [peer_pool[(spoofed + i) % len(peer_pool)]]
            for data in datagrams:
                try:
                    spoofer.send(data, src, dst)
                except OSError:
                    spoof_errors += 1
        spoofed += spoof_batch
        for s in streams:
            try:
                streamed += s.send(pool[sent % len(pool)])
            except (BlockingIOError, OSError):
                pass
        lag = sent / rate_hz - (time.monotonic() - t0)
        if lag > 0:
            if sim_clock is not None:
                select.select([sim_clock.sock], [], [], lag)
            elif stop is not None:
                stop.wait(lag)
            else:
                time.sleep(lag)
    udp.close()
    for s in streams:
        s.close()
    out = {"datagrams": sent, "send_errors": errors, "tcp_bytes": streamed, "seconds": time.monotonic() - t0,
           "spoofed": spoofed, "spoof_errors": spoof_errors, "kinds": junk.counts}
    if spoofer is not None:
        spoofer.close()
    if sim_clock is not None:
        out["clock_readings"] = sim_clock.readings
        sim_clock.close()
    return out


def _spoof_pair(text: str) -> tuple[tuple[str, int], tuple[str, int]]:
    src, arrow, dst = text.partition(">")
    if not arrow:
        raise ValueError(f"--spoof wants SOURCE>TARGET (HOST:PORT>HOST:PORT), got {text!r}")
    return parse_addr(src), parse_addr(dst)


def main(argv: list[str] | None = None) -> int:

    p = argparse.ArgumentParser(prog="python -m hexlink.testing.junk",
                                description="Spray hostile datagrams at MAVLink endpoints (loopback testing).")
    p.add_argument("--target", action="append", default=[], metavar="HOST:PORT", help="a UDP endpoint (repeatable)")
    p.add_argument("--tcp", action="append", default=[], metavar="HOST:PORT", help="a TCP server to stream junk to")
    p.add_argument("--rate", type=float, default=5000.0, help="datagrams per second in all")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--system", type=int, default=1, help="the system id the junk imitates")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--spoof", action="append", default=[], metavar="SOURCE>TARGET",
                   help="datagrams to TARGET that seem to come from SOURCE, a link's peer (raw socket: root)")
    p.add_argument("--spoof-rate", type=float, default=1000.0, help="spoofed datagrams per second in all")
    p.add_argument("--clock-from", metavar="HOST:PORT",
                   help="bind here and read the flight's simulation time from the vehicle's telemetry")
    p.add_argument("--commands", action="store_true",
                   help="valid commands and parameter writes, unsigned or wrongly signed (for a signed vehicle)")
    args = p.parse_args(argv)
    try:
        targets = [parse_addr(t) for t in args.target]
        tcp = [parse_addr(t) for t in args.tcp]
        spoof = [_spoof_pair(t) for t in args.spoof]
        clock = parse_addr(args.clock_from) if args.clock_from else None
    except ValueError as exc:
        p.error(str(exc))
    every = targets + tcp + [a for pair in spoof for a in pair] + ([clock] if clock else [])
    if not all(t[0].startswith("127.") for t in every):
        p.error("loopback addresses only")
    # SIGTERM ends the spray early and still prints what was sent (a test stops it when its flight ends)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    print(json.dumps(spray(targets, args.rate, args.seconds, args.system, args.seed, tcp, spoof, args.spoof_rate,
                           clock, args.commands, stop)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
