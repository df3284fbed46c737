"""The MAVLink boundary of the simulator <-> flight-controller link: messages, units, frame identity.

Everything that knows a MAVLink field name for the sim link lives here (docs/sitl.md has the contract):

- sim -> FC, one datagram per controller tick: ``SYSTEM_TIME``, ``ATTITUDE``, ``LOCAL_POSITION_NED``.
  The frame's identity is its simulation time in whole microseconds, carried exactly by
  ``SYSTEM_TIME.time_unix_usec`` (64 bits: on this link it is simulation time since the start, not Unix
  time); ``time_boot_ms`` of all three is that time in ms (1 ms resolution, used only to tie the three
  messages together).
- sim -> FC, in the datagram of every N-th frame (a few times a second): ``BATTERY_STATUS`` of battery 0, the
  pack's voltage in ``voltages[0]`` (the others UINT16_MAX: no cell voltages), ``current_battery`` [cA],
  ``current_consumed`` [mAh], ``energy_consumed`` [hJ], ``battery_remaining`` [%], -1 where not measured. A
  controller may ignore it; one that reads it sees the pack as a power module or smart battery reports it.
- FC -> sim: ``SERVO_OUTPUT_RAW`` with six PWMs [us] and ``time_usec`` = the answered frame's time modulo
  2**32 (the field is 32 bits and wraps after 71.6 minutes; ``echo_age_us`` compares modulo 2**32), or
  PX4-style ``HIL_ACTUATOR_CONTROLS`` (64-bit ``time_usec``, controls 0..1 mapped onto the PWM range).

Frames are NED/FRD on the wire and NWU/FLU inside the code; ``hexlink.link.frames`` converts.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink.link import fastcodec
from hexlink.link.frames import frame_from_ned, frame_to_ned
from hexlink.link.state import BatteryReport, SensorFrame

FC_COMPONENT_ID = 1                                  # MAV_COMP_ID_AUTOPILOT1
SIM_COMPONENT_ID = mavlink.MAV_COMP_ID_USER1         # 25: the simulator ("hardware") side
ECHO_MODULUS = 1 << 32
N_MOTORS = 6
PWM_VALID_US = (800, 2200)                           # outside this (and not 0 = channel off): rejected


def frame_time_us(tick: int, rate_hz: float) -> int:
    """Simulation time of controller tick ``tick`` in whole microseconds: the frame's identity."""
    return int(round(tick * 1_000_000 / rate_hz))


class StampedFrame(NamedTuple):
    t_us: int                    # simulation time [us]: the frame's identity
    frame: SensorFrame           # NWU / FLU


class MotorAnswer(NamedTuple):
    echo_us: int                 # time of the frame answered: mod 2**32 (SERVO_OUTPUT_RAW) or exact (HIL_...)
    pwm_us: tuple[int, ...]      # six pulse widths [us]
    exact: bool                  # True when echo_us is the full 64-bit time


class Codec:
    """One MAVLink 2 endpoint identity: packs with its own sequence numbers, parses what arrives.

    ``parse`` takes one datagram and parses it on its own: nothing carries over from one datagram (or one
    sender) to the next, so half a message in one datagram can never complete with bytes of another.
    ``parse_stream`` keeps the parser's state between calls, for a byte stream (a TCP connection) that has
    a codec of its own. Whatever the bytes, parsing never raises: what is not a message is counted.
    """

    def __init__(self, system_id: int, component_id: int, mavlink2_only: bool = False):
        if not (1 <= system_id <= 255 and 0 <= component_id <= 255):
            raise ValueError(f"MAVLink ids out of range: system {system_id}, component {component_id}")
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.system_id = system_id
        self.component_id = component_id
        self.mavlink2_only = mavlink2_only       # the sim link is MAVLink 2: a MAVLink 1 frame is rejected
        self.tx = self.mav                        # packs (a separate, signing object once signing is on)
        self._signing_clock = None
        self.bad_data = 0
        self.unknown = 0
        self.mavlink1 = 0

    def sign_outgoing(self, secret_key: bytes, link_id: int, clock) -> None:
        """Sign every frame packed from now on with ``secret_key`` (MAVLink 2 signing), its timestamp never
        behind ``clock()`` (signing units). Parsing is unaffected: checking incoming signatures is the caller's
        (pymavlink's own check moves a stream's clock before it verifies the signature)."""
        tx = mavlink.MAVLink(None, srcSystem=self.system_id, srcComponent=self.component_id)
        tx.signing.secret_key = bytes(secret_key)
        tx.signing.link_id = link_id & 0xFF
        tx.signing.sign_outgoing = True
        tx.signing.timestamp = clock()
        tx.seq = self.mav.seq
        self.tx, self._signing_clock = tx, clock

    def pack_fields(self, layout: fastcodec.Layout, *fields) -> bytes:
        """A sim-link message packed by the precompiled codec (``hexlink.link.fastcodec``), with this codec's ids
        and sequence numbers: the bytes ``pack(layout.cls(*fields))`` gives, at a fraction of the cost."""
        if self._signing_clock is not None:
            return self.pack(layout.cls(*fields))
        tx = self.tx
        buf = layout.pack(tx.seq, self.system_id, self.component_id, *fields)
        tx.seq = (tx.seq + 1) & 255
        return buf

    def pack(self, msg) -> bytes:
        tx = self.tx
        if self._signing_clock is not None:
            now = self._signing_clock()
            if now > tx.signing.timestamp:
                tx.signing.timestamp = now
        buf = msg.pack(tx)
        tx.seq = (tx.seq + 1) & 255
        return buf

    def parse(self, data: bytes) -> list:
        """Complete messages in one datagram; corrupt bytes (bad CRC, bad length, half a message) are counted in
        ``bad_data``, messages of an id this dialect does not know in ``unknown``, and both are skipped. A
        datagram of nothing but whole sim-link messages takes the precompiled path; any other goes through
        pymavlink's parser."""
        fast = fastcodec.parse(data)
        if fast is not None:
            return fast
        self._reset_parser()
        msgs = self.parse_stream(data)
        if self.mav.buf_len() > 0:
            self.bad_data += 1                     # a message cut short by the end of the datagram
        return msgs

    def _reset_parser(self) -> None:
        mav = self.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False

    def parse_stream(self, data: bytes) -> list:
        """Complete messages in the next bytes of a stream (the parser keeps a partial message for later)."""
        try:
            msgs = self.mav.parse_buffer(data)
        except Exception:                          # pymavlink's parser on bytes it did not expect: junk, counted
            self.bad_data += 1
            self._reset_parser()
            return []
        if not msgs:
            return []
        good = []
        for m in msgs:
            kind = m.get_type()
            if kind == "BAD_DATA":
                self.bad_data += 1
            elif kind.startswith("UNKNOWN_"):
                self.unknown += 1
            elif self.mavlink2_only and m.get_msgbuf()[0] != mavlink.PROTOCOL_MARKER_V2:
                self.mavlink1 += 1
            else:
                good.append(m)
        return good

    @property
    def rejected(self) -> int:
        """Everything parsing threw away."""
        return self.bad_data + self.unknown + self.mavlink1


# --- sim -> FC -----------------------------------------------------------------------------------------

def encode_sensor_frame(codec: Codec, t_us: int, frame_nwu: SensorFrame | Sequence[float]) -> list[bytes]:
    """The three messages of one sensor frame, each packed (a datagram is their concatenation)."""
    x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r = frame_to_ned(frame_nwu)
    ms = (t_us // 1000) & 0xFFFFFFFF
    pack = codec.pack_fields
    return [pack(fastcodec.SYSTEM_TIME, t_us, ms), pack(fastcodec.ATTITUDE, ms, roll, pitch, yaw, p, q, r),
            pack(fastcodec.LOCAL_POSITION_NED, ms, x, y, z, vx, vy, vz)]


def encode_system_time(codec: Codec, t_us: int) -> bytes:
    """A frame's time alone (the raw-sensor link's frames start with it: the answer echoes it)."""
    return codec.pack_fields(fastcodec.SYSTEM_TIME, t_us, (t_us // 1000) & 0xFFFFFFFF)


UINT16_MAX = 65535
BATTERY_MAX_V = 65.534                               # voltages[0] in mV (UINT16_MAX is "no voltage")


def encode_battery_status(codec: Codec, voltage_v: float, current_a: float, consumed_mah: float, energy_j: float,
                          remaining_pct: int) -> bytes:
    """The pack's BATTERY_STATUS (battery 0, all functions, LiPo; temperature unknown), each value clamped to its
    field."""
    mv = clamp_int(voltage_v * 1000.0, 0, UINT16_MAX - 1)
    return codec.pack_fields(fastcodec.BATTERY_STATUS, 0, mavlink.MAV_BATTERY_FUNCTION_ALL,
                             mavlink.MAV_BATTERY_TYPE_LIPO, 32767, [mv] + [UINT16_MAX] * 9,
                             clamp_int(current_a * 100.0, -1, 32767), clamp_int(consumed_mah, -1, 2**31 - 1),
                             clamp_int(energy_j / 100.0, -1, 2**31 - 1), clamp_int(remaining_pct, -1, 100), 0, 0,
                             [0, 0, 0, 0], 0, 0)


def decode_battery_status(msg) -> BatteryReport | None:
    """Battery 0's BATTERY_STATUS as a report; None for another battery or one without a usable pack voltage
    (voltages[0] UINT16_MAX or 0). -1 (and anything below it) in a current, consumed or remaining field is "not
    measured"."""
    if msg.id != 0:
        return None
    mv = msg.voltages[0]
    if not 0 < mv < UINT16_MAX:
        return None
    cur, used, left = msg.current_battery, msg.current_consumed, msg.battery_remaining
    return BatteryReport(mv / 1000.0, cur / 100.0 if cur >= 0 else None, float(used) if used >= 0 else None,
                         left if 0 <= left <= 100 else None)


def clamp_int(v: float, lo: int, hi: int) -> int:
    """``v`` rounded into an integer field of [lo, hi] (NaN: lo), so no value can make a message fail to pack."""
    if not v == v:
        return lo
    return lo if v <= lo else hi if v >= hi else int(round(v))


class FrameAssembler:
    """Turns the ATTITUDE + LOCAL_POSITION_NED (+ SYSTEM_TIME) messages of one datagram into sensor frames.

    A frame is whole within one datagram: it is complete when an ATTITUDE and a LOCAL_POSITION_NED with the
    same ``time_boot_ms`` are in it, in either order. Its time is the SYSTEM_TIME with that ``time_boot_ms``
    if one came before them (exact microseconds), else ``time_boot_ms * 1000``. A part of a frame left over
    at the end of a datagram is dropped and counted (``ignored``): no datagram can complete another's frame.
    Messages of other kinds are not frames: they are returned to the caller as ``others``.
    """

    def __init__(self) -> None:
        self._att = None
        self._pos = None
        self._time_ms = -1
        self._time_us = 0
        self.ignored = 0          # messages of a frame that never completed

    def feed(self, msgs: Iterable) -> tuple[list[StampedFrame], list]:
        """The frames and the other messages of one datagram's messages."""
        self._att = self._pos = None
        self._time_ms = -1
        frames, others = self._assemble(msgs)
        self.ignored += (self._att is not None) + (self._pos is not None)
        self._att = self._pos = None
        return frames, others

    def _assemble(self, msgs: Iterable) -> tuple[list[StampedFrame], list]:
        frames: list[StampedFrame] = []
        others = []
        for m in msgs:
            kind = m.get_type()
            if kind == "SYSTEM_TIME":
                self._time_ms, self._time_us = m.time_boot_ms, m.time_unix_usec
            elif kind == "ATTITUDE":
                if self._att is not None:
                    self.ignored += 1
                self._att = m
            elif kind == "LOCAL_POSITION_NED":
                if self._pos is not None:
                    self.ignored += 1
                self._pos = m
            else:
                others.append(m)
                continue
            att, pos = self._att, self._pos
            if att is None or pos is None:
                continue
            if att.time_boot_ms != pos.time_boot_ms:
                # keep the newer of the two; the older one's partner was lost
                if _ms_newer(att.time_boot_ms, pos.time_boot_ms):
                    self._pos = None
                else:
                    self._att = None
                self.ignored += 1
                continue
            ms = att.time_boot_ms
            t_us = self._time_us if self._time_ms == ms else ms * 1000
            frames.append(StampedFrame(t_us, frame_from_ned(
                (pos.x, pos.y, pos.z, pos.vx, pos.vy, pos.vz,
                 att.roll, att.pitch, att.yaw, att.rollspeed, att.pitchspeed, att.yawspeed))))
            self._att = self._pos = None
        return frames, others


def _ms_newer(a: int, b: int) -> bool:
    return 0 < ((a - b) & 0xFFFFFFFF) < (1 << 31)


def frame_is_finite(frame: Sequence[float]) -> bool:
    return all(math.isfinite(v) for v in frame)


# The envelope of a believable sensor frame: a frame outside it (finite, but no vehicle flies there) is refused
# like a NaN, so no absurd value reaches the controller's arithmetic or the ground-station messages.
FRAME_LIMITS = (1e6,) * 3 + (1e4,) * 3 + (4.0,) * 3 + (1e4,) * 3   # m, m/s, rad, rad/s
_POS_LIMIT, _VEL_LIMIT, _ANGLE_LIMIT, _RATE_LIMIT = FRAME_LIMITS[::3]


def frame_is_believable(frame: Sequence[float]) -> bool:
    """Finite and inside ``FRAME_LIMITS`` (positions within 1000 km, speeds 10 km/s, angles 4 rad, rates
    10^4 rad/s). NaN fails every comparison, infinities the bounds. Spelled out: once per tick."""
    x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r = frame
    P, V, A, W = _POS_LIMIT, _VEL_LIMIT, _ANGLE_LIMIT, _RATE_LIMIT
    return (-P <= x <= P and -P <= y <= P and -P <= z <= P and -V <= vx <= V and -V <= vy <= V and -V <= vz <= V
            and -A <= roll <= A and -A <= pitch <= A and -A <= yaw <= A and -W <= p <= W and -W <= q <= W
            and -W <= r <= W)


# --- FC -> sim -----------------------------------------------------------------------------------------

def encode_servo_output(codec: Codec, t_us: int, pwm_us: Sequence[int]) -> bytes:
    s = pwm_us
    return codec.pack_fields(fastcodec.SERVO_OUTPUT_RAW, t_us & 0xFFFFFFFF, 0, s[0], s[1], s[2], s[3], s[4], s[5],
                             0, 0, 0, 0, 0, 0, 0, 0, 0, 0)


ANSWER_KINDS = ("SERVO_OUTPUT_RAW", "HIL_ACTUATOR_CONTROLS")   # the messages a controller may answer a frame with


def decode_motor_answer(msg, pwm_min_us: int = 1000, pwm_max_us: int = 2000) -> MotorAnswer | None:
    """A SERVO_OUTPUT_RAW (port 0) or HIL_ACTUATOR_CONTROLS as six PWMs; None if it is not a valid answer."""
    kind = msg.get_type()
    if kind == "SERVO_OUTPUT_RAW":
        if msg.port != 0:
            return None
        pwm = (msg.servo1_raw, msg.servo2_raw, msg.servo3_raw, msg.servo4_raw, msg.servo5_raw, msg.servo6_raw)
        lo, hi = PWM_VALID_US
        off = False
        for p in pwm:
            if not lo <= p <= hi:
                if p:
                    return None
                off = True
        if off:
            pwm = tuple(p if p else pwm_min_us for p in pwm)          # 0 = channel off: stopped
        return MotorAnswer(msg.time_usec, pwm, False)
    if kind == "HIL_ACTUATOR_CONTROLS":
        c = msg.controls[:N_MOTORS]
        if not all(math.isfinite(v) and -0.01 <= v <= 1.01 for v in c):
            return None
        span = pwm_max_us - pwm_min_us
        pwm = tuple(int(math.floor(pwm_min_us + span * min(1.0, max(0.0, v)) + 0.5)) for v in c)
        return MotorAnswer(msg.time_usec, pwm, True)
    return None


def echo_age_us(sent_t_us: int, answer: MotorAnswer) -> int:
    """How far behind the frame sent at ``sent_t_us`` the answered frame is [us]: 0 answers it, > 0 is an
    older frame, < 0 a frame not yet sent. SERVO_OUTPUT_RAW's 32-bit echo is compared modulo 2**32."""
    if answer.exact:
        return sent_t_us - answer.echo_us
    d = (sent_t_us - answer.echo_us) % ECHO_MODULUS
    return d if d < ECHO_MODULUS // 2 else d - ECHO_MODULUS


STATUSTEXT_BYTES = 50          # STATUSTEXT's text field
MAX_CHUNKS = 256               # chunk_seq is a uint8


def statustext(severity: int, text: str):
    """One STATUSTEXT (MAV_SEVERITY, at most 50 ASCII bytes, longer text cut): the simulator's hardware faults on
    the sim link, which are short."""
    return mavlink.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:STATUSTEXT_BYTES], 0, 0)


def statustexts(severity: int, text: str, chunk_id: int) -> list:
    """``text`` whole, as STATUSTEXTs: one (``id`` 0) when it fits in 50 bytes, else MAVLink 2 chunks of 50 bytes
    sharing ``chunk_id`` (1..65535) with ``chunk_seq`` 0, 1, ..., as MAVProxy and QGroundControl reassemble them.
    A chunk shorter than 50 bytes ends the text, so one that fills its last chunk is followed by an empty one."""
    data = text.encode("ascii", "replace")
    if len(data) <= STATUSTEXT_BYTES:
        return [mavlink.MAVLink_statustext_message(severity, data, 0, 0)]
    chunks = [data[i:i + STATUSTEXT_BYTES] for i in range(0, len(data), STATUSTEXT_BYTES)][:MAX_CHUNKS]
    if len(chunks[-1]) == STATUSTEXT_BYTES and len(chunks) < MAX_CHUNKS:
        chunks.append(b"")
    return [mavlink.MAVLink_statustext_message(severity, c, chunk_id, seq) for seq, c in enumerate(chunks)]


class TextAssembler:
    """Whole texts from STATUSTEXTs, chunked ones (``id`` != 0) joined in ``chunk_seq`` order once their last
    chunk (shorter than 50 bytes) arrives; a chunk lost on the way leaves its place out. Bounded: at most
    ``pending`` unfinished texts are kept, the oldest dropped first."""

    def __init__(self, pending: int = 16):
        self.pending = pending
        self.parts: dict[tuple[int, int, int], dict[int, str]] = {}

    def feed(self, msg) -> str | None:
        text = msg.text if isinstance(msg.text, str) else msg.text.decode("ascii", "replace")
        chunk_id = getattr(msg, "id", 0)
        if not chunk_id:
            return text
        key = (msg.get_srcSystem(), msg.get_srcComponent(), chunk_id)
        parts = self.parts.setdefault(key, {})
        parts[msg.chunk_seq] = text
        if len(text.encode("ascii", "replace")) < STATUSTEXT_BYTES:
            del self.parts[key]
            return "".join(parts[i] for i in sorted(parts))
        while len(self.parts) > self.pending:
            del self.parts[next(iter(self.parts))]
        return None


# --- ids -----------------------------------------------------------------------------------------------

def sender(msg) -> tuple[int, int]:
    return msg.get_srcSystem(), msg.get_srcComponent()
