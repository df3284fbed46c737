"""``hexlink check-fc HOST:PORT``: check a flight-controller process against the sim-link contract (docs/sitl.md).

The checker plays the simulator in lockstep: it binds one UDP socket (127.0.0.1, any port unless ``--bind``),
sends sensor frames built by the simulator's own wire layer (``hexlink.link.wire``) to the controller's sim-link
address and reads the answers as the simulator reads them. It sends nothing to ground-station ports and needs
no reference flown: any valid PWMs pass. Each check prints one line, PASS or FAIL and what was seen; the exit
code is 0 only when every check passes (1 otherwise, 2 for a usage error).

The checks run in one session in this order, each on from where the last left simulated time:

link, answers, echo, answer-format, pwm-range, duplicate, late-frame, gap, junk, mavlink1, half-frame, nan-frame,
foreign-system, message-order, no-system-time, extra-message, battery-message, foreign-sender, reset, echo-wrap,
new-simulator.

The controller must be in lockstep (answer each frame as it arrives): a controller ticking on its own clock
sends its last answer again every tick, and fails ``answers`` and the checks that expect silence by design.

``--sensors raw`` checks a controller on the raw-sensor link (docs/sitl.md, "Raw sensors"): each frame is SYSTEM_TIME,
HIL_STATE_QUATERNION and a HIL_SENSOR of a vehicle at rest at home. The frame-layout checks of the state link
(half-frame, nan-frame, message-order, no-system-time) become its own: nan-sensor (a HIL_SENSOR with NaN values:
the frame is still answered), bad-gps (a fix off the earth: answered), no-system-time (HIL_SENSOR alone: not
answered).
"""

from __future__ import annotations

import argparse
import math
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink.link.airframe import Home
from hexlink.link.endpoints import FC_SIM_PORT, LOOPBACK, format_addr, parse_addr, resolve_addr
from hexlink.link.raw_sensors import (
    ACCEL,
    BARO,
    GYRO,
    MAG,
    ImuSample,
    TruthSample,
    encode_hil_sensor,
    encode_hil_state_quaternion,
)
from hexlink.link.wire import (
    ANSWER_KINDS,
    N_MOTORS,
    PWM_VALID_US,
    SIM_COMPONENT_ID,
    Codec,
    MotorAnswer,
    decode_motor_answer,
    echo_age_us,
    encode_battery_status,
    encode_sensor_frame,
    encode_system_time,
    frame_time_us,
    statustext,
)
from hexlink.testing.junk import Junk

G = 9.80665
# the raw-sensor frames: a vehicle at rest, level, at the flight controller's default home (CMAC)
AT_REST_IMU = ImuSample(0, (0.0, 0.0, -G), (0.0, 0.0, 0.0), (0.22, 0.05, -0.52), 945.0, 584.0, 15.0,
                        ACCEL | GYRO | MAG | BARO)
AT_REST_TRUTH = TruthSample(0, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), Home().latitude_deg, Home().longitude_deg,
                            Home().altitude_amsl_m, (0.0, 0.0, 0.0), (0.0, 0.0, -G))

LEVEL = (0.0,) * 12           # NWU: on the ground at home, level, at rest
RESET_BACK_US = 1_000_000     # docs/sitl.md: time back by more than 1 s is a new simulator, less a late frame
PEER_RELEASE_S = 2.0          # docs/sitl.md: a new simulator is heard after the old one's 2 s of silence
WRAP_US = 1 << 32
DESCRIPTION = "Check a flight-controller process against the sim-link contract of docs/sitl.md, one line per check."
JUNK_KINDS = ("random_bytes", "truncated", "mavlink1", "unknown_id", "absurd_answer")


class Reply(NamedTuple):
    kind: str
    echo_us: int                      # the message's time_usec as sent
    answer: MotorAnswer | None        # None: the simulator would reject it
    mavlink2: bool
    system_id: int
    component_id: int


@dataclass
class Result:
    name: str
    ok: bool
    detail: str


class NoLink(Exception):
    """The controller never answered: nothing else can be checked."""


@dataclass
class Session:
    """The checker's simulator: one socket, one MAVLink identity, simulated time that only it moves."""

    fc: tuple[str, int]
    system_id: int
    rate_hz: float
    timeout_s: float
    quiet_s: float
    bind: tuple[str, int] = (LOOPBACK, 0)
    sock: socket.socket = field(init=False)
    codec: Codec = field(init=False)
    tick: int = 0                     # the last frame's tick; its time is frame_time_us(tick, rate)
    offset_us: int = 0                # added to tick times after a jump (echo-wrap)
    replies: list[Reply] = field(default_factory=list)   # every answer seen, for answer-format / pwm-range
    sensors: str = "state"            # the frames: "state" (ATTITUDE + LOCAL_POSITION_NED) or "raw" (HIL_SENSOR)

    def __post_init__(self) -> None:
        self.sock = self.open(self.bind)
        self.codec = Codec(self.system_id, SIM_COMPONENT_ID)

    @staticmethod
    def open(bind: tuple[str, int]) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(bind)
        return s

    def close(self) -> None:
        self.sock.close()

    @property
    def t_us(self) -> int:
        return self.offset_us + frame_time_us(self.tick, self.rate_hz)

    @property
    def period_us(self) -> int:
        return frame_time_us(1, self.rate_hz)

    def parts(self, t_us: int, state=LEVEL, codec: Codec | None = None) -> list[bytes]:
        codec = codec or self.codec
        if self.sensors == "raw":                 # at rest whatever ``state`` says: the raw checks need no other
            return [encode_system_time(codec, t_us),
                    encode_hil_state_quaternion(codec, AT_REST_TRUTH._replace(t_us=t_us)),
                    encode_hil_sensor(codec, AT_REST_IMU._replace(t_us=t_us))]
        return encode_sensor_frame(codec, t_us, state)

    def frame(self, t_us: int, state=LEVEL, codec: Codec | None = None) -> bytes:
        return b"".join(self.parts(t_us, state, codec))

    def next_frame(self, skip: int = 0) -> tuple[int, bytes]:
        self.tick += 1 + skip
        return self.t_us, self.frame(self.t_us)

    def send(self, data: bytes, sock: socket.socket | None = None) -> None:
        (sock or self.sock).sendto(data, self.fc)

    def receive(self, until: float, sock: socket.socket | None = None) -> list[Reply] | None:
        """The answers in the next datagram from the controller before ``until`` (monotonic), None when none came."""
        sock = sock or self.sock
        while True:
            left = until - time.monotonic()
            if left <= 0:
                return None
            sock.settimeout(left)
            try:
                data, sender = sock.recvfrom(65535)
            except (TimeoutError, BlockingIOError, ConnectionRefusedError):
                continue
            if sender != self.fc:
                continue
            out = []
            for m in self.codec.parse(data):
                if m.get_type() not in ANSWER_KINDS:
                    continue
                r = Reply(m.get_type(), m.time_usec, decode_motor_answer(m), m.get_msgbuf()[0] == 0xFD,
                          m.get_srcSystem(), m.get_srcComponent())
                out.append(r)
            self.replies += out
            return out

    def ask(self, data: bytes, t_us: int, sock: socket.socket | None = None) -> tuple[Reply | None, list[Reply]]:
        """Send a frame; its answer (the first echoing ``t_us``) within the timeout, and whatever else came first."""
        self.send(data, sock)
        until = time.monotonic() + self.timeout_s
        others: list[Reply] = []
        while (got := self.receive(until, sock)) is not None:
            for r in got:
                if echoes(r, t_us):
                    return r, others
                others.append(r)
        return None, others

    def quiet(self, data: list[bytes], sock: socket.socket | None = None) -> list[Reply]:
        """Send datagrams that must go unanswered; every answer seen within the quiet window."""
        for d in data:
            self.send(d, sock)
        until = time.monotonic() + self.quiet_s
        seen: list[Reply] = []
        while (got := self.receive(until, sock)) is not None:
            seen += got
        return seen

    def link(self, link_timeout_s: float, sock: socket.socket | None = None) -> Reply | None:
        """Frame 0 sent (the same bytes) until answered, as the simulator links; then any answers to the
        resends drained."""
        data = self.frame(self.t_us, codec=Codec(self.system_id, SIM_COMPONENT_ID))
        end = time.monotonic() + link_timeout_s
        while time.monotonic() < end:
            self.send(data, sock)
            until = min(end, time.monotonic() + 0.1)
            while (got := self.receive(until, sock)) is not None:
                for r in got:
                    if echoes(r, self.t_us):
                        drain = time.monotonic() + 0.1
                        while self.receive(drain, sock) is not None:
                            pass
                        return r
        return None

    def answered_next(self, what: str) -> str | None:
        """None when the next new frame is answered with its time, else what went wrong."""
        t, data = self.next_frame()
        r, _ = self.ask(data, t)
        return None if r is not None else f"after {what}, no answer to the next frame (t={t} us)"


def echoes(r: Reply, t_us: int) -> bool:
    if r.kind == "HIL_ACTUATOR_CONTROLS":
        return r.echo_us == t_us
    return echo_age_us(t_us, MotorAnswer(r.echo_us, (), False)) == 0


def same_answer(a: Reply, b: Reply) -> bool:
    return a.echo_us == b.echo_us and a.answer == b.answer and a.kind == b.kind


def describe_pwm(r: Reply) -> str:
    return str(r.answer.pwm_us) if r.answer is not None else f"(invalid {r.kind})"


def describe(replies: list[Reply]) -> str:
    return ", ".join(f"{r.kind} time_usec={r.echo_us}" for r in replies[:3]) + ("..." if len(replies) > 3 else "")


def unasked(s: Session, seen: list[Reply]) -> str:
    """What came back when nothing should have: answers to the datagram itself, or answers to the last frame sent
    again (a controller answering on its own clock, or answering every datagram)."""
    again = [r for r in seen if echoes(r, s.t_us)]
    if len(again) == len(seen):
        return f"the last frame's answer sent again {len(seen)} time(s)"
    return f"answered: {describe([r for r in seen if r not in again])}"


# --- the checks ----------------------------------------------------------------------------------------------

def check_answers(s: Session, frames: int) -> list[Result]:
    """Frames sent one at a time, as lockstep does: the first answer after each send is its answer (its echo
    judged by ``echo``); a second answer to the frame before, or anything after the last, is an extra."""
    missing, wrong, extra, answered = [], [], 0, 0
    prev_t, prev_ok = s.t_us, True              # the link's frame, answered
    for _ in range(frames):
        t, data = s.next_frame()
        s.send(data)
        until = time.monotonic() + s.timeout_s
        got_one = ok = False
        while not got_one and (got := s.receive(until)) is not None:
            for r in got:
                if got_one:
                    extra += 1
                elif prev_ok and echoes(r, prev_t):
                    extra += 1                   # the previous frame answered twice
                else:
                    got_one, ok = True, echoes(r, t)
                    if not ok:
                        wrong.append((t, r.echo_us))
        if got_one:
            answered += 1
        else:
            missing.append(t)
        prev_t, prev_ok = t, ok
    until = time.monotonic() + s.quiet_s
    while (tail := s.receive(until)) is not None:
        extra += len(tail)
    detail = f"{frames} frames, {answered} answered within {s.timeout_s:g} s, {extra} extra answers"
    if missing:
        detail += f"; first unanswered t={missing[0]} us"
    echo = f"{answered - len(wrong)} of {answered} answers echo the frame's time (SYSTEM_TIME.time_unix_usec mod 2^32)"
    if wrong:
        echo += f"; frame t={wrong[0][0]} us answered with time_usec={wrong[0][1]}"
    return [Result("answers", not missing and not extra, detail), Result("echo", answered > 0 and not wrong, echo)]


def check_format(s: Session) -> list[Result]:
    bad = [r for r in s.replies if not (r.mavlink2 and r.system_id == s.system_id)]
    fmt = Result("answer-format", bool(s.replies) and not bad,
                 f"{len(s.replies)} answers, MAVLink 2 from system {s.system_id}" if not bad else
                 f"{len(bad)} of {len(s.replies)} answers not MAVLink 2 from system {s.system_id} (first: "
                 f"{'MAVLink 2' if bad[0].mavlink2 else 'MAVLink 1'}, system {bad[0].system_id}); the simulator "
                 f"ignores them")
    lo, hi = PWM_VALID_US
    rejected = [r for r in s.replies if r.answer is None or len(r.answer.pwm_us) != N_MOTORS]
    pwms = [p for r in s.replies if r.answer is not None for p in r.answer.pwm_us]
    span = f"PWM {min(pwms)}..{max(pwms)} us" if pwms else "no PWMs"
    rng = Result("pwm-range", bool(s.replies) and not rejected,
                 f"six PWMs per answer in {lo}..{hi} us or 0 (port 0 for SERVO_OUTPUT_RAW): {span}" if not rejected
                 else f"{len(rejected)} of {len(s.replies)} answers rejected by the simulator (a PWM outside "
                      f"{lo}..{hi} and not 0, port != 0, or controls outside 0..1)")
    return [fmt, rng]


def check_duplicate(s: Session) -> Result:
    t, data = s.next_frame()
    first, _ = s.ask(data, t)
    if first is None:
        return Result("duplicate", False, f"no answer to frame t={t} us")
    for n in range(3):
        again, others = s.ask(data, t)       # the same datagram, byte for byte: a resend
        if again is None:
            return Result("duplicate", False, f"resend {n + 1} of frame t={t} us not answered"
                          + (f" (got {describe(others)})" if others else ""))
        if not same_answer(first, again):
            return Result("duplicate", False, f"resend of t={t} us answered differently: PWM "
                                              f"{describe_pwm(first)} then {describe_pwm(again)}")
    return Result("duplicate", True, "a frame resent 3 times got the same answer each time")


def check_late(s: Session) -> Result:
    old_t = s.t_us - 3 * s.period_us
    seen = s.quiet([s.frame(old_t)])
    if seen:
        return Result("late-frame", False, f"a frame 3 ticks older than the last (t={old_t} us) should get no "
                                           f"answer; got {unasked(s, seen)}")
    problem = s.answered_next("a late frame")
    return Result("late-frame", problem is None, problem or "a frame older than the last (< 1 s) got no answer")


def check_gap(s: Session) -> Result:
    t, data = s.next_frame(skip=10)
    r, _ = s.ask(data, t)
    if r is None:
        return Result("gap", False, f"no answer to the first frame after 10 lost ones (t={t} us)")
    problem = s.answered_next("a gap")
    return Result("gap", problem is None, problem or "answered after 10 lost frames, and on")


def check_ignored(s: Session, name: str, what: str, datagrams: list[bytes]) -> Result:
    seen = s.quiet(datagrams)
    if seen:
        return Result(name, False, f"{what} should get no answer; got {unasked(s, seen)}")
    problem = s.answered_next(what)
    return Result(name, problem is None, problem or f"{what}: ignored, and the next frame answered")


def check_junk(s: Session) -> Result:
    junk = Junk(s.system_id, seed=1)
    datagrams = [junk.datagram(k) for k in JUNK_KINDS for _ in range(4)]
    parts = s.parts(s.t_us + s.period_us)
    bad_crc = bytearray(b"".join(parts))
    if s.sensors == "raw":
        bad_crc[len(parts[0]) - 1] ^= 0xFF      # SYSTEM_TIME's CRC fails: a datagram of sensors with no frame time
    else:
        bad_crc[-5] ^= 0xFF                     # inside LOCAL_POSITION_NED: its CRC fails, the frame is half
    datagrams += [bytes(bad_crc), b"", b"\xfd"]
    return check_ignored(s, "junk", f"{len(datagrams)} junk datagrams (random bytes, cut frames, a MAVLink 1 "
                                    "message, unknown ids, answers, bad CRC)", datagrams)


def check_mavlink1(s: Session) -> Result:
    return check_ignored(s, "mavlink1", "a whole frame in MAVLink 1", [mavlink1_frame(s, s.t_us + s.period_us)])


def mavlink1_frame(s: Session, t_us: int) -> bytes:
    """A whole frame on the ground, every message in MAVLink 1 (the sim link is MAVLink 2 only)."""
    mav = Codec(s.system_id, SIM_COMPONENT_ID).mav
    ms = (t_us // 1000) & 0xFFFFFFFF
    if s.sensors == "raw":
        i = AT_REST_IMU
        msgs = (mavlink.MAVLink_system_time_message(t_us, ms),
                mavlink.MAVLink_hil_sensor_message(t_us, *i.accel, *i.gyro, *i.mag, i.pressure_hpa, 0.0,
                                                   i.pressure_alt_m, i.temperature_c, i.updated, 0))
        return b"".join(m.pack(mav, force_mavlink1=True) for m in msgs)
    msgs = (mavlink.MAVLink_system_time_message(t_us, ms), mavlink.MAVLink_attitude_message(ms, *(0.0,) * 6),
            mavlink.MAVLink_local_position_ned_message(ms, *(0.0,) * 6))
    return b"".join(m.pack(mav, force_mavlink1=True) for m in msgs)


def check_half(s: Session) -> Result:
    t = s.t_us + s.period_us
    p = s.parts(t)
    return check_ignored(s, "half-frame", "SYSTEM_TIME + ATTITUDE without LOCAL_POSITION_NED", [p[0] + p[1]])


def check_nan(s: Session) -> Result:
    t = s.t_us + s.period_us
    nan_frame = s.frame(t, (0.0, 0.0, math.nan) + (0.0,) * 9)
    return check_ignored(s, "nan-frame", "a frame with z = NaN", [nan_frame])


def check_foreign_system(s: Session) -> Result:
    other = s.system_id % 254 + 1
    t = s.t_us + s.period_us
    data = s.frame(t, codec=Codec(other, SIM_COMPONENT_ID))
    return check_ignored(s, "foreign-system", f"a frame from system {other}", [data])


def check_layouts(s: Session) -> list[Result]:
    out = []
    t = s.t_us + s.period_us
    p = s.parts(t)
    r, _ = s.ask(p[0] + p[2] + p[1], t)
    s.tick += 1
    out.append(Result("message-order", r is not None, "a frame with LOCAL_POSITION_NED before ATTITUDE: answered"
                      if r is not None else f"no answer to SYSTEM_TIME + LOCAL_POSITION_NED + ATTITUDE (t={t} us)"))
    # ATTITUDE + LOCAL_POSITION_NED alone: the time is time_boot_ms * 1000, so pick a tick on a whole ms
    s.tick += 1
    s.offset_us += -s.t_us % 1000
    t = s.t_us
    p = s.parts(t)
    r, _ = s.ask(p[1] + p[2], t)
    out.append(Result("no-system-time", r is not None, f"ATTITUDE + LOCAL_POSITION_NED alone: answered with "
                      f"time_boot_ms * 1000 = {t} us" if r is not None else
                      f"no answer echoing time_boot_ms * 1000 = {t} us to a frame without SYSTEM_TIME"))
    t, data = s.next_frame()
    text = s.codec.pack(statustext(4, "ESC: test"))
    r, _ = s.ask(data + text, t)
    out.append(Result("extra-message", r is not None, "a frame followed by a STATUSTEXT in its datagram: answered"
                      if r is not None else f"no answer to a frame with a STATUSTEXT in its datagram (t={t} us)"))
    out.append(check_battery_message(s))
    return out


def check_battery_message(s: Session) -> Result:
    t, data = s.next_frame()
    battery = encode_battery_status(s.codec, 16.2, 13.0, 120.0, 7000.0, 97)
    r, _ = s.ask(data + battery, t)
    return Result("battery-message", r is not None, "a frame with the simulator's BATTERY_STATUS in its datagram: "
                  "answered" if r is not None else f"no answer to a frame with a BATTERY_STATUS in its datagram "
                                                   f"(t={t} us)")


def check_foreign_sender(s: Session) -> Result:
    t = s.t_us + s.period_us
    other = s.open((s.bind[0], 0))
    try:
        other.sendto(s.frame(t, codec=Codec(s.system_id, SIM_COMPONENT_ID)), s.fc)
        seen = s.quiet([])
        until = time.monotonic() + 0.05
        while (got := s.receive(until, other)) is not None:
            seen += got
    finally:
        other.close()
    if seen:
        return Result("foreign-sender", False, f"a frame from another address while linked should get no answer; "
                                               f"got {unasked(s, seen)}")
    problem = s.answered_next("a frame from another address")
    return Result("foreign-sender", problem is None, problem or "a frame from another address while linked: "
                                                                "ignored")


def check_reset(s: Session) -> Result:
    if s.t_us < 2 * RESET_BACK_US:
        # a step back of 1 s or less is a late frame, not a reset: first move simulated time past 2 s
        s.offset_us += 2 * RESET_BACK_US - s.t_us
        problem = s.answered_next("a jump to 2 s")
        if problem:
            return Result("reset", False, problem)
    back_from = s.t_us
    s.tick, s.offset_us = 0, 0
    r, _ = s.ask(s.frame(0), 0)
    if r is None:
        return Result("reset", False, f"time back from {back_from} to 0 us (a new simulator): no answer to t=0")
    for _ in range(5):
        problem = s.answered_next("a reset")
        if problem:
            return Result("reset", False, problem)
    return Result("reset", True, f"time back from {back_from} us to 0: answered from t=0 on")


def check_wrap(s: Session) -> Result:
    s.offset_us = WRAP_US - 3 * s.period_us - frame_time_us(s.tick + 1, s.rate_hz)
    times = []
    for _ in range(6):
        t, data = s.next_frame()
        r, others = s.ask(data, t)
        if r is None:
            got = f" (got {describe(others)})" if others else ""
            return Result("echo-wrap", False, f"frame t={t} us: no answer echoing t mod 2^32 = {t % WRAP_US}{got}")
        times.append(t)
    return Result("echo-wrap", True, f"frames at {times[0]}..{times[-1]} us (past 2^32 us, 71.6 min) echoed "
                                     "modulo 2^32")


def check_new_simulator(s: Session) -> Result:
    """A second socket (a restarted simulator elsewhere) starting at t=0 after the first has been silent 2 s."""
    time.sleep(PEER_RELEASE_S + 0.3)
    other = s.open((s.bind[0], 0))
    try:
        s.tick, s.offset_us = 0, 0
        r = s.link(3.0, other)
        if r is None:
            return Result("new-simulator", False, f"a new simulator at {format_addr(other.getsockname())} after "
                                                  f"{PEER_RELEASE_S:g} s of silence: frame 0 never answered")
        t, data = s.next_frame()
        r, _ = s.ask(data, t, other)
        if r is None:
            return Result("new-simulator", False, "the new simulator's second frame was not answered")
        # leave the controller past 2 s of simulated time: the next simulator (or check-fc run) starting at 0 is
        # then a reset, not a late frame
        s.offset_us += 2 * RESET_BACK_US - s.t_us
        t, data = s.next_frame()
        r, _ = s.ask(data, t, other)
        if r is None:
            return Result("new-simulator", False, f"the new simulator's frame after a jump to t={t} us was not "
                                                  "answered")
    finally:
        other.close()
    return Result("new-simulator", True, f"after {PEER_RELEASE_S:g} s of silence a simulator at a new address "
                                         "starting at t=0 was answered")


def check_raw_layouts(s: Session) -> list[Result]:
    """The raw-sensor link's own: hostile sensor values leave the frame answered; no SYSTEM_TIME, no frame."""
    out = []
    t, data = s.next_frame()
    bad = encode_hil_sensor(s.codec, AT_REST_IMU._replace(t_us=t, gyro=(math.nan, math.inf, 1e9)))
    r, _ = s.ask(encode_system_time(s.codec, t) + bad, t)
    out.append(Result("nan-sensor", r is not None, "a HIL_SENSOR with NaN and infinite rates: dropped, the frame "
                      "answered" if r is not None else
                      f"no answer to a frame whose HIL_SENSOR is not finite (t={t} us)"))
    t, data = s.next_frame()
    off_earth = s.codec.pack(mavlink.MAVLink_hil_gps_message(t, 3, 950_000_000, 0, 0, 80, 120, 0, 0, 0, 0, 0, 10, 0,
                                                                0))
    r, _ = s.ask(data + off_earth, t)
    out.append(Result("bad-gps", r is not None, "a HIL_GPS at latitude 95 deg in the frame: dropped, the frame "
                      "answered" if r is not None else f"no answer to a frame with a HIL_GPS off the earth (t={t} us)"))
    t = s.t_us + s.period_us
    out.append(check_ignored(s, "no-system-time", "a HIL_SENSOR without SYSTEM_TIME",
                             [encode_hil_sensor(s.codec, AT_REST_IMU._replace(t_us=t))]))
    out.append(check_battery_message(s))
    return out


STEPS: tuple[Callable[[Session], Result | list[Result]], ...] = (
    check_duplicate, check_late, check_gap, check_junk, check_mavlink1, check_half, check_nan, check_foreign_system,
    check_layouts, check_foreign_sender, check_reset, check_wrap, check_new_simulator)
RAW_STEPS: tuple[Callable[[Session], Result | list[Result]], ...] = (
    check_duplicate, check_late, check_gap, check_junk, check_mavlink1, check_foreign_system, check_raw_layouts,
    check_foreign_sender, check_reset, check_wrap, check_new_simulator)


def run_checks(s: Session, frames: int = 400, link_timeout_s: float = 5.0) -> list[Result]:
    """Every check, in order; once the controller has answered frame 0, one failing check does not stop the rest."""
    results: list[Result] = []
    r = s.link(link_timeout_s)
    if r is None:
        raise NoLink(f"no answer echoing t=0 to frame 0 from {format_addr(s.fc)} within {link_timeout_s:g} s "
                     f"(frames from system {s.system_id}; is the controller listening, on this instance?)")
    results.append(Result("link", True, f"frame 0 answered by {format_addr(s.fc)}"))
    results += check_answers(s, frames)
    for step in RAW_STEPS if s.sensors == "raw" else STEPS:
        got = step(s)
        results += got if isinstance(got, list) else [got]
    # answer-format and pwm-range judge every answer of the session; they are listed after echo
    at = next(i for i, x in enumerate(results) if x.name == "echo") + 1
    return results[:at] + check_format(s) + results[at:]


# --- command line --------------------------------------------------------------------------------------------

def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("address", metavar="HOST:PORT",
                        help="the controller's sim-link address (hexlink fc listens on 127.0.0.1:9002 + 10 N)")
    parser.add_argument("--system-id", type=int, default=None,
                        help="MAVLink system id of the link (default: N + 1 when PORT is 9002 + 10 N, else 1)")
    parser.add_argument("--rate", type=float, default=400.0, help="controller tick rate of the frames [Hz] "
                                                                  "(default 400)")
    parser.add_argument("--bind", default=None, metavar="HOST:PORT",
                        help="the checker's own address (default 127.0.0.1, any port)")
    parser.add_argument("--timeout", type=float, default=0.5, help="wait this long for each answer [s] "
                                                                   "(default 0.5)")
    parser.add_argument("--quiet-window", type=float, default=0.3,
                        help="how long a datagram that must go unanswered is watched [s] (default 0.3)")
    parser.add_argument("--frames", type=int, default=400, help="frames of the answers check (default 400)")
    parser.add_argument("--link-timeout", type=float, default=5.0,
                        help="wait this long for the first answer [s] (default 5)")
    parser.add_argument("--sensors", choices=("state", "raw"), default="state",
                        help="the frames: state (the default) or raw (HIL_SENSOR, the controller's --sensors raw)")


def default_system_id(port: int) -> int:
    n, rest = divmod(port - FC_SIM_PORT, 10)
    return n + 1 if rest == 0 and 0 <= n <= 254 else 1


def run(args: argparse.Namespace) -> int:
    try:
        fc = resolve_addr(parse_addr(args.address))
        bind = resolve_addr(parse_addr(args.bind)) if args.bind else (LOOPBACK, 0)
        system_id = args.system_id if args.system_id is not None else default_system_id(fc[1])
        if not 1 <= system_id <= 255:
            raise ValueError(f"--system-id must be in 1..255, got {system_id}")
        if not (math.isfinite(args.rate) and 1.0 <= args.rate <= 10000.0):
            raise ValueError(f"--rate must be in [1, 10000] Hz, got {args.rate}")
        for name in ("timeout", "quiet_window", "link_timeout"):
            if not (math.isfinite(getattr(args, name)) and getattr(args, name) > 0):
                raise ValueError(f"--{name.replace('_', '-')} must be > 0")
        if args.frames < 1:
            raise ValueError("--frames must be >= 1")
        session = Session(fc, system_id, args.rate, args.timeout, args.quiet_window, bind, sensors=args.sensors)
    except (ValueError, OSError) as exc:
        print(f"check-fc: error: {exc}", file=sys.stderr)
        return 2
    print(f"check-fc: {format_addr(fc)}, system {system_id}, {args.rate:g} Hz, {args.sensors} frames, from "
          f"{format_addr(session.sock.getsockname())}", flush=True)
    try:
        results = run_checks(session, args.frames, args.link_timeout)
    except NoLink as exc:
        results = [Result("link", False, str(exc))]
    finally:
        session.close()
    for res in results:
        print(f"{'PASS' if res.ok else 'FAIL'} {res.name}: {res.detail}", flush=True)
    failed = [r.name for r in results if not r.ok]
    print(f"check-fc: {len(results) - len(failed)} of {len(results)} checks pass"
          + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hexlink.testing.check_fc", description=DESCRIPTION)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
