"""Hypothesis strategies for hostile MAVLink: frames of any message of the dialect that are well formed on
the wire (right header and CRC, so they reach the parser's inner paths and the code behind it) but carry
hostile content, from our own system id or a stranger, in MAVLink 2 or 1, signed with a key nobody holds;
and datagrams built from them, damaged or concatenated, next to raw noise and the ``hexlink.testing.junk``
kinds.

Two ways to fill a message: ``raw_frames`` draws the payload as bytes (every bit pattern: NaN, infinities and
denormals in float fields, every integer, payloads shorter or longer than the message; one draw per frame, so
a campaign runs fast), and ``messages`` draws field by field (special floats and range ends far more often),
used for the messages a link actually acts on (``focus``).

Used by the property tests of the default suite and, at high example counts, by ``tools/fuzz_link.py``.
Needs hypothesis (the ``test`` extra).
"""

from __future__ import annotations

import math
import struct
from functools import cache

from hypothesis import assume
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink.link.state import SensorFrame
from hexlink.link.wire import SIM_COMPONENT_ID, Codec, encode_sensor_frame
from hexlink.testing.junk import KINDS, Junk

M = mavlink
MESSAGE_CLASSES = tuple(sorted(M.mavlink_map.values(), key=lambda c: c.id))
# What each receiving end acts on: where the field-by-field messages aim.
SIM_LINK_TO_FC = (M.MAVLink_system_time_message, M.MAVLink_attitude_message, M.MAVLink_local_position_ned_message,
                  M.MAVLink_statustext_message)
SIM_LINK_TO_SIM = (M.MAVLink_servo_output_raw_message, M.MAVLink_hil_actuator_controls_message)
GCS_TO_FC = (M.MAVLink_command_long_message, M.MAVLink_command_int_message, M.MAVLink_set_mode_message,
             M.MAVLink_param_set_message, M.MAVLink_param_request_read_message,
             M.MAVLink_set_position_target_local_ned_message, M.MAVLink_set_position_target_global_int_message,
             M.MAVLink_request_data_stream_message, M.MAVLink_mission_count_message,
             M.MAVLink_file_transfer_protocol_message, M.MAVLink_timesync_message, M.MAVLink_heartbeat_message,
             M.MAVLink_setup_signing_message, M.MAVLink_mission_item_int_message, M.MAVLink_mission_item_message,
             M.MAVLink_mission_request_int_message, M.MAVLink_mission_request_message,
             M.MAVLink_mission_request_list_message, M.MAVLink_mission_ack_message,
             M.MAVLink_mission_clear_all_message, M.MAVLink_mission_write_partial_list_message,
             M.MAVLink_mission_set_current_message)
_INT_RANGES = {"int8_t": (-2**7, 2**7 - 1), "uint8_t": (0, 2**8 - 1), "int16_t": (-2**15, 2**15 - 1),
               "uint16_t": (0, 2**16 - 1), "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1),
               "int64_t": (-2**63, 2**63 - 1), "uint64_t": (0, 2**64 - 1)}
_SPECIAL_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e38, -1e38, 3.4e38, 1e-45, 7e6, -3e9)
_V2_HEADER = struct.Struct("<BBBBBBBHB")
_V1_HEADER = struct.Struct("<BBBBBB")


def _float_value(double: bool) -> st.SearchStrategy[float]:
    return st.one_of(st.sampled_from(_SPECIAL_FLOATS),
                     st.floats(allow_nan=True, allow_infinity=True, width=64 if double else 32))


def _int_value(kind: str) -> st.SearchStrategy[int]:
    lo, hi = _INT_RANGES[kind]
    return st.one_of(st.sampled_from((lo, hi, 0, 1)), st.integers(lo, hi))


_STRUCT_CODES = {"int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i", "uint32_t": "I",
                 "int64_t": "q", "uint64_t": "Q", "float": "f", "double": "d"}
LONG_ARRAY = 8


def _field(kind: str, length: int) -> st.SearchStrategy:
    if kind == "char":
        return st.binary(max_size=max(length, 1))
    one = _float_value(kind == "double") if kind in ("float", "double") else _int_value(kind)
    if not length:
        return one
    if length <= LONG_ARRAY:
        return st.lists(one, min_size=length, max_size=length)
    # a long array (an FTP payload, 16 controls) as one draw of bytes: every bit pattern, at the cost of one
    layout = struct.Struct("<" + _STRUCT_CODES[kind] * length)
    return st.binary(min_size=layout.size, max_size=layout.size).map(lambda b: list(layout.unpack(b)))


@cache
def _message_of(cls) -> st.SearchStrategy:
    fields = [_field(kind, length) for kind, length in zip(cls.fieldtypes, cls.array_lengths)]
    return st.tuples(*fields).map(lambda values: cls(*values))


@cache
def messages(classes=GCS_TO_FC) -> st.SearchStrategy:
    """A message object of one of ``classes``, every field drawn over its whole type range (strategies are built
    once per set of classes: building them is what costs)."""
    return st.one_of(*(_message_of(c) for c in classes))


_ANY_ID = st.integers(0, 255)


@cache
def _system(system_id: int) -> st.SearchStrategy[int]:
    return st.one_of(st.just(system_id), _ANY_ID)


def _source(draw, system_id: int) -> tuple[int, int]:
    return draw(_system(system_id)), draw(_ANY_ID)


@st.composite
def packed(draw, system_id: int, classes=GCS_TO_FC) -> bytes:
    """A field-by-field message on the wire: MAVLink 2 (sometimes signed with a key nobody holds) or, for ids
    below 256, MAVLink 1."""
    msg = draw(messages(classes))
    mav = M.MAVLink(None, *_source(draw, system_id))
    mavlink1 = msg.id < 256 and draw(st.integers(0, 9)) == 0
    if not mavlink1 and draw(st.integers(0, 9)) == 0:
        mav.signing.secret_key = draw(st.binary(min_size=32, max_size=32))
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = draw(st.integers(0, 2**48 - 1))
    try:
        return msg.pack(mav, force_mavlink1=mavlink1)
    except (struct.error, OverflowError, ValueError, TypeError):    # pymavlink itself cannot pack it
        assume(False)


def _crc(header_tail: bytes, payload: bytes, crc_extra: int) -> bytes:
    crc = M.x25crc(header_tail + payload)
    crc.accumulate(bytes((crc_extra,)))
    return struct.pack("<H", crc.crc)


@cache
def _payload(size: int) -> st.SearchStrategy[bytes]:
    return st.binary(max_size=min(size + 4, 255))       # a MAVLink payload length is one byte


@st.composite
def raw_frames(draw, system_id: int, classes=MESSAGE_CLASSES) -> bytes:
    """A frame of any message with a payload of drawn bytes and a valid CRC; sometimes MAVLink 1, sometimes with
    a signature that cannot verify."""
    cls = draw(st.sampled_from(classes))
    payload = draw(_payload(cls.unpacker.size))
    src, comp = _source(draw, system_id)
    seq = draw(st.integers(0, 255))
    if cls.id < 256 and draw(st.integers(0, 9)) == 0:
        header = _V1_HEADER.pack(0xFE, len(payload), seq, src, comp, cls.id)
        return header + payload + _crc(header[1:], payload, cls.crc_extra)
    signed = draw(st.integers(0, 9)) == 0
    header = _V2_HEADER.pack(0xFD, len(payload), 1 if signed else 0, 0, seq, src, comp, cls.id & 0xFFFF, cls.id >> 16)
    frame = header + payload + _crc(header[1:], payload, cls.crc_extra)
    return frame + (draw(st.binary(min_size=13, max_size=13)) if signed else b"")


_BELIEVABLE = st.lists(st.floats(-3, 3, width=32), min_size=12, max_size=12)
_ANY_FRAME = st.lists(_float_value(False), min_size=12, max_size=12)


@st.composite
def sensor_frames(draw, system_id: int) -> bytes:
    """A whole sensor frame (SYSTEM_TIME + ATTITUDE + LOCAL_POSITION_NED) of ``system_id``: half of them believable
    (the controller flies on them), half with any float32 values (NaN, infinite, beyond the envelope)."""
    values = draw(st.one_of(_BELIEVABLE, _ANY_FRAME))
    values = [v if not math.isfinite(v) or abs(v) <= 3.4e38 else math.copysign(3.4e38, v) for v in values]
    t_us = draw(st.integers(0, 2**64 - 1))
    return b"".join(encode_sensor_frame(Codec(system_id, SIM_COMPONENT_ID), t_us, SensorFrame(*values)))


_PWMS = st.one_of(st.lists(st.integers(800, 2200), min_size=16, max_size=16),
                  st.lists(st.one_of(st.integers(800, 2200), st.sampled_from((0, 799, 2201, 65535)),
                                     st.integers(0, 65535)), min_size=16, max_size=16))


@st.composite
def motor_answers(draw, system_id: int) -> bytes:
    """SERVO_OUTPUT_RAW from the controller of ``system_id``, as the simulator expects it (port 0, PWMs mostly in
    range) with any echo time, or on another port, or with PWMs out of range."""
    pwm = draw(_PWMS)
    port = draw(st.sampled_from((0, 0, 0, 1, 255)))
    msg = M.MAVLink_servo_output_raw_message(draw(st.integers(0, 2**32 - 1)), port, *pwm)
    return msg.pack(M.MAVLink(None, system_id, draw(st.sampled_from((1, 1, 0, 25)))))


@st.composite
def damaged(draw, data: bytes) -> bytes:
    """``data`` cut short, with a bit flipped, or with bytes inserted: the CRC now fails (or the length lies)."""
    if not data:
        return data
    how = draw(st.sampled_from(("cut", "flip", "insert")))
    i = draw(st.integers(0, len(data) - 1))
    if how == "cut":
        return data[:i]
    if how == "flip":
        return data[:i] + bytes([data[i] ^ (1 << draw(st.integers(0, 7)))]) + data[i + 1:]
    return data[:i] + draw(st.binary(min_size=1, max_size=8)) + data[i:]


@st.composite
def datagrams(draw, system_id: int, focus=GCS_TO_FC, plausible=None) -> bytes:
    """What a hostile sender could put in one UDP datagram aimed at a link of ``system_id`` that acts on the
    ``focus`` messages; ``plausible`` (``sensor_frames``, ``motor_answers``) makes what that link takes in, so
    the code behind its checks runs too."""
    kinds = ["noise", "junk", "any", "focus", "damaged"] + (["plausible", "plausible"] if plausible is not None else [])
    kind = draw(st.sampled_from(kinds))
    if kind == "noise":
        return draw(st.binary(max_size=600))
    if kind == "junk":
        return Junk(system_id, draw(st.integers(0, 2**32 - 1))).datagram(draw(st.sampled_from(KINDS)))
    if kind == "plausible":
        return draw(plausible)
    one = packed(system_id, focus) if kind == "focus" else st.one_of(raw_frames(system_id),
                                                                     packed(system_id, focus))
    data = b"".join(draw(st.lists(one, min_size=1, max_size=4)))
    return draw(damaged(data)) if kind == "damaged" else data
