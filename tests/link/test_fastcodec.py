"""The precompiled sim-link codec against pymavlink's: byte-identical frames out, field-identical messages in,
on random fields (whole type ranges, NaN and infinities), sequence numbers and ids; and whatever it does not
take whole goes to pymavlink."""

from __future__ import annotations

import math
import struct

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink.link import fastcodec
from hexlink.link.fastcodec import LAYOUTS, RAW_SENSOR_MESSAGES, SIM_LINK_MESSAGES
from hexlink.testing.strategies import damaged

FAST = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
_INT = {"uint8_t": (0, 255), "uint16_t": (0, 65535), "uint32_t": (0, 2**32 - 1), "uint64_t": (0, 2**64 - 1),
        "int8_t": (-128, 127), "int16_t": (-2**15, 2**15 - 1), "int32_t": (-2**31, 2**31 - 1),
        "int64_t": (-2**63, 2**63 - 1)}
float32 = st.one_of(st.floats(width=32, allow_nan=True, allow_infinity=True),
                    st.sampled_from([0.0, -0.0, math.nan, math.inf, -math.inf, 3.4e38, 1e-45]))


def _value(kind: str):
    if kind == "float":
        return float32
    lo, hi = _INT[kind]
    return st.one_of(st.integers(lo, hi), st.sampled_from([lo, hi, 0]))


@st.composite
def message(draw):
    cls = draw(st.sampled_from(SIM_LINK_MESSAGES + RAW_SENSOR_MESSAGES))
    counts = LAYOUTS[cls.id].counts
    fields = [draw(st.lists(_value(kind), min_size=n, max_size=n)) if n > 1 else draw(_value(kind))
              for kind, n in zip(cls.fieldtypes, counts)]
    return cls, fields


ids = st.tuples(st.integers(0, 255), st.integers(1, 255), st.integers(0, 255))      # seq, system, component


def _pymavlink_pack(cls, fields, seq, system, component) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    mav.seq = seq
    return cls(*fields).pack(mav)


def _same(a, b) -> bool:
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return struct.pack("<d", a) == struct.pack("<d", b) or (math.isnan(a) and math.isnan(b))
    return a == b


@FAST
@given(message(), ids)
def test_a_packed_frame_is_byte_identical_to_pymavlinks(msg, header):
    cls, fields = msg
    seq, system, component = header
    assert LAYOUTS[cls.id].pack(seq, system, component, *fields) == _pymavlink_pack(cls, fields, seq, system,
                                                                                    component)


@FAST
@given(st.lists(st.tuples(message(), ids), min_size=1, max_size=4))
def test_a_datagram_parses_to_the_fields_pymavlink_finds(frames):
    data = b"".join(_pymavlink_pack(cls, fields, *header) for (cls, fields), header in frames)
    fast = fastcodec.parse(data)
    slow = mavlink.MAVLink(None).parse_buffer(data)
    assert fast is not None and len(fast) == len(slow) == len(frames)
    for f, s in zip(fast, slow):
        assert f.get_type() == s.get_type() and bytes(f.get_msgbuf()) == bytes(s.get_msgbuf())
        assert (f.get_srcSystem(), f.get_srcComponent(), f.get_seq()) == (s.get_srcSystem(), s.get_srcComponent(),
                                                                          s.get_seq())
        assert all(_same(getattr(f, n), getattr(s, n)) for n in s.get_fieldnames())


@FAST
@given(st.data())
def test_what_the_fast_parser_takes_pymavlink_takes_the_same_and_the_rest_it_leaves(data):
    """Damaged, foreign or signed datagrams: either the fast parser declines (None) and pymavlink judges, or it
    agrees with pymavlink message for message, with nothing rejected."""
    (cls, fields), header = data.draw(message()), data.draw(ids)
    good = _pymavlink_pack(cls, fields, *header)
    other = data.draw(st.sampled_from([b"", mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(
        mavlink.MAVLink(None, 1, 1)), _pymavlink_pack(cls, fields, *header)[:-3]]))
    datagram = data.draw(st.one_of(damaged(good + other), st.just(good + other)))
    fast = fastcodec.parse(datagram)
    if fast is None:
        return
    slow = mavlink.MAVLink(None).parse_buffer(datagram) or []
    assert [m.get_type() for m in fast] == [m.get_type() for m in slow]
    assert all(bytes(f.get_msgbuf()) == bytes(s.get_msgbuf()) for f, s in zip(fast, slow))


def test_every_sim_link_message_is_compiled_arrays_included():
    """BATTERY_STATUS carries two arrays (voltages[10], voltages_ext[4]): they pack and parse as pymavlink's."""
    assert {layout.name for layout in LAYOUTS.values()} >= {"SYSTEM_TIME", "ATTITUDE", "LOCAL_POSITION_NED",
                                                            "SERVO_OUTPUT_RAW", "BATTERY_STATUS"}
    b = fastcodec.BATTERY_STATUS
    assert dict(zip(b.fieldnames, b.counts))["voltages"] == 10
    fields = [0, 1, 1, 32767, [16800] + [65535] * 9, 1300, 250, 3000, 95, 0, 1, [0, 0, 0, 0], 0, 0]
    (msg,) = fastcodec.parse(b.pack(7, 1, 25, *fields))
    assert msg.voltages == [16800] + [65535] * 9 and msg.current_consumed == 250 and msg.voltages_ext == [0] * 4
    assert b.pack(7, 1, 25, *fields) == _pymavlink_pack(b.cls, fields, 7, 1, 25)


def test_signed_mavlink1_and_unknown_frames_are_left_to_pymavlink():
    att = mavlink.MAVLink_attitude_message(5, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
    signed = mavlink.MAVLink(None, 1, 1)
    signed.signing.secret_key, signed.signing.sign_outgoing = bytes(32), True
    assert fastcodec.parse(att.pack(signed)) is None
    assert fastcodec.parse(att.pack(mavlink.MAVLink(None, 1, 1), force_mavlink1=True)) is None
    assert fastcodec.parse(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mavlink.MAVLink(None))) is None
    assert fastcodec.parse(b"") == []


def test_the_table_crc_matches_pymavlinks():
    crc = fastcodec._table_crc()
    for data in (b"", b"\x00", bytes(range(256)), b"hexlink" * 40):
        assert crc(data) == mavlink.x25crc(data).crc
        assert crc(b"\x27", crc(data)) == mavlink.x25crc(data + b"\x27").crc
