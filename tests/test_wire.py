"""The sim link's MAVLink layer: wire codec, frame assembly, motor answers, ports, overrides, logs, clocks."""

from __future__ import annotations

import json
import math
import os
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink import clock, logs
from hexlink.config import ConfigError, apply_overrides, parse_override
from hexlink.endpoints import (
    FC_SIM_PORT,
    GCS_UDP_PORT,
    LOOPBACK,
    MAX_INSTANCE,
    SIM_PORT,
    Instance,
    format_addr,
    parse_addr,
)
from hexlink.logs import STATE_COLUMNS, StateLog, TlogWriter, json_safe, load_states, write_json
from hexlink.udp import UdpLink
from hexlink.wire import (
    ECHO_MODULUS,
    FC_COMPONENT_ID,
    SIM_COMPONENT_ID,
    Codec,
    FrameAssembler,
    MotorAnswer,
    SensorFrame,
    decode_motor_answer,
    echo_age_us,
    encode_sensor_frame,
    encode_servo_output,
    frame_is_finite,
    frame_time_us,
    sender,
)
from sim.params import VehicleParams

FRAME = (1.5, 2.25, 3.0, -0.5, 0.75, 1.25, 0.1, 0.2, 0.3, 0.01, -0.02, 0.03)   # NWU / FLU
F32 = struct.Struct("<f")


def f32(v: float) -> float:
    """``v`` rounded to float32, as MAVLink carries it."""
    return F32.unpack(F32.pack(v))[0]


def angle_diff(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def sim_codec() -> Codec:
    return Codec(1, SIM_COMPONENT_ID)


def fc_codec() -> Codec:
    return Codec(1, FC_COMPONENT_ID)


def round_trip(t_us: int, frame, split: bool = False) -> tuple[list[SensorFrame], FrameAssembler]:
    tx, rx = sim_codec(), fc_codec()
    bufs = encode_sensor_frame(tx, t_us, frame)
    asm = FrameAssembler()
    frames: list[SensorFrame] = []
    if split:
        for b in bufs:
            got, others = asm.feed(rx.parse(b))
            assert others == []
            frames += got
    else:
        got, others = asm.feed(rx.parse(b"".join(bufs)))
        assert others == []
        frames += got
    assert rx.bad_data == 0
    return frames, asm


def assert_frame_close(got: tuple[float, ...], want: tuple[float, ...]) -> None:
    assert len(got) == 12
    for i, (g, w) in enumerate(zip(got, want)):
        if i == 8:
            assert angle_diff(g, w) <= 4e-7, (i, g, w)
        else:
            assert g == pytest.approx(w, rel=1e-6, abs=1e-7), (i, g, w)


# --- sensor frames: round trip ---------------------------------------------------------------------------

@pytest.mark.parametrize("t_us", [0, 2500, 1_234_567, 2**32 - 1, 2**32, 2**32 + 123_457,
                                  5 * 2**32 * 1000 + 7, 2**53 + 3])
def test_sensor_frame_round_trip_exact_time(t_us):
    frames, asm = round_trip(t_us, FRAME)
    assert len(frames) == 1
    got = frames[0]
    assert isinstance(got, SensorFrame)
    assert got.t_us == t_us
    assert type(got.t_us) is int
    assert_frame_close(got.frame, FRAME)
    assert asm.ignored == 0


def test_sensor_frame_values_are_float32_of_input():
    frames, _ = round_trip(10_000, FRAME)
    got = frames[0].frame
    for i in range(12):
        if i != 8:
            assert got[i] == f32(FRAME[i])


def test_sensor_frame_messages_on_the_wire_are_ned():
    tx, rx = sim_codec(), fc_codec()
    t_us = 2**32 + 1_234_567
    msgs = rx.parse(b"".join(encode_sensor_frame(tx, t_us, FRAME)))
    assert [m.get_type() for m in msgs] == ["SYSTEM_TIME", "ATTITUDE", "LOCAL_POSITION_NED"]
    st_msg, att, pos = msgs
    ms = t_us // 1000
    assert st_msg.time_unix_usec == t_us
    assert st_msg.time_boot_ms == att.time_boot_ms == pos.time_boot_ms == ms
    x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r = FRAME
    # NWU -> NED: x kept, y and z negated (z up 3 m is z = -3 down)
    assert pos.x == f32(x)
    assert pos.y == f32(-y) and pos.y < 0
    assert pos.z == f32(-z) and pos.z < 0
    assert (pos.vx, pos.vy, pos.vz) == (f32(vx), f32(-vy), f32(-vz))
    # Euler (roll, pitch, yaw) -> (roll, -pitch, -yaw); FLU -> FRD rates (p, -q, -r)
    assert att.roll == f32(roll)
    assert att.pitch == f32(-pitch) and att.pitch < 0
    assert att.yaw == f32(-yaw) and att.yaw < 0
    assert (att.rollspeed, att.pitchspeed, att.yawspeed) == (f32(p), f32(-q), f32(-r))
    assert all(sender(m) == (1, SIM_COMPONENT_ID) for m in msgs)


def test_sensor_frame_yaw_on_the_wire_is_wrapped():
    tx, rx = sim_codec(), fc_codec()
    frame = FRAME[:8] + (-math.pi,) + FRAME[9:]           # -yaw = +pi wraps to -pi in NED
    att = rx.parse(encode_sensor_frame(tx, 0, frame)[1])[0]
    assert att.yaw == f32(-math.pi)
    frames, _ = round_trip(0, frame)
    assert angle_diff(frames[0].frame[8], -math.pi) < 1e-6
    frame = FRAME[:8] + (-math.pi + 1e-3,) + FRAME[9:]
    att = rx.parse(encode_sensor_frame(tx, 0, frame)[1])[0]
    assert att.get_type() == "ATTITUDE"
    assert att.yaw == pytest.approx(math.pi - 1e-3, abs=1e-6)
    frames, _ = round_trip(0, frame)
    assert angle_diff(frames[0].frame[8], frame[8]) < 1e-6


def test_time_boot_ms_is_time_in_ms_modulo_2_32():
    tx, rx = sim_codec(), fc_codec()
    t_us = (2**32 + 7) * 1000 + 999
    msgs = rx.parse(b"".join(encode_sensor_frame(tx, t_us, FRAME)))
    assert all(m.time_boot_ms == 7 for m in msgs)
    assert msgs[0].time_unix_usec == t_us


def test_split_across_feed_calls_and_byte_chunks():
    frames, asm = round_trip(7_777_777, FRAME, split=True)
    assert [f.t_us for f in frames] == [7_777_777]
    # the datagram cut at arbitrary byte boundaries: the parser keeps partial messages
    tx, rx = sim_codec(), fc_codec()
    data = b"".join(encode_sensor_frame(tx, 7_777_777, FRAME))
    asm = FrameAssembler()
    out = []
    for i in range(0, len(data), 7):
        got, others = asm.feed(rx.parse(data[i:i + 7]))
        assert others == []
        out += got
    assert len(out) == 1 and out[0].t_us == 7_777_777
    assert_frame_close(out[0].frame, FRAME)


@pytest.mark.parametrize("order", [(0, 2, 1), (2, 0, 1), (2, 1, 0), (1, 2, 0), (0, 1, 2)])
def test_assembles_in_any_message_order_with_system_time_first_or_not(order):
    tx, rx = sim_codec(), fc_codec()
    t_us = 3_000_001
    msgs = rx.parse(b"".join(encode_sensor_frame(tx, t_us, FRAME)))
    asm = FrameAssembler()
    frames = []
    for i in order:
        got, _ = asm.feed([msgs[i]])
        frames += got
    assert len(frames) == 1
    assert_frame_close(frames[0].frame, FRAME)
    system_time_before_frame = order.index(0) < max(order.index(1), order.index(2))
    # exact microseconds when SYSTEM_TIME came first, else time_boot_ms * 1000
    assert frames[0].t_us == (t_us if system_time_before_frame else 3_000_000)


def test_local_position_before_attitude_assembles():
    tx, rx = sim_codec(), fc_codec()
    st_b, att_b, pos_b = encode_sensor_frame(tx, 42_500, FRAME)
    asm = FrameAssembler()
    assert asm.feed(rx.parse(st_b)) == ([], [])
    assert asm.feed(rx.parse(pos_b)) == ([], [])
    frames, others = asm.feed(rx.parse(att_b))
    assert others == [] and len(frames) == 1 and frames[0].t_us == 42_500


def test_mismatched_time_boot_ms_does_not_assemble():
    rx = fc_codec()
    tx = sim_codec()
    att = rx.parse(tx.pack(mavlink.MAVLink_attitude_message(10, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)))
    pos = rx.parse(tx.pack(mavlink.MAVLink_local_position_ned_message(11, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0)))
    asm = FrameAssembler()
    frames, _ = asm.feed(att + pos)
    assert frames == []
    assert asm.ignored == 1
    # the newer (pos, 11) is kept: its own ATTITUDE completes frame 11
    att11 = rx.parse(tx.pack(mavlink.MAVLink_attitude_message(11, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)))
    frames, _ = asm.feed(att11)
    assert [f.t_us for f in frames] == [11_000]


def test_mismatch_keeps_newer_across_ms_wrap():
    rx, tx = fc_codec(), sim_codec()
    pos_old = rx.parse(tx.pack(mavlink.MAVLink_local_position_ned_message(0xFFFFFFFF, 1, 2, 3, 0, 0, 0)))
    att_new = rx.parse(tx.pack(mavlink.MAVLink_attitude_message(0, 0.1, 0.2, 0.3, 0, 0, 0)))
    pos_new = rx.parse(tx.pack(mavlink.MAVLink_local_position_ned_message(0, 1, 2, 3, 0, 0, 0)))
    asm = FrameAssembler()
    assert asm.feed(pos_old + att_new)[0] == []
    frames, _ = asm.feed(pos_new)
    assert [f.t_us for f in frames] == [0]


def test_stale_system_time_is_not_used_for_a_later_frame():
    tx, rx = sim_codec(), fc_codec()
    asm = FrameAssembler()
    st0, att0, pos0 = encode_sensor_frame(tx, 1_000_123, FRAME)
    _, att1, pos1 = encode_sensor_frame(tx, 2_000_456, FRAME)
    frames, _ = asm.feed(rx.parse(st0 + att0 + pos0 + att1 + pos1))
    assert [f.t_us for f in frames] == [1_000_123, 2_000_000]


def test_duplicate_message_counts_ignored_and_others_passed_through():
    tx, rx = sim_codec(), fc_codec()
    st_b, att_b, pos_b = encode_sensor_frame(tx, 5_000, FRAME)
    hb = tx.pack(mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 3))
    asm = FrameAssembler()
    frames, others = asm.feed(rx.parse(st_b + att_b + hb + att_b + pos_b))
    assert len(frames) == 1
    assert [m.get_type() for m in others] == ["HEARTBEAT"]
    assert asm.ignored == 1


def test_consecutive_frames_at_400_hz():
    tx, rx = sim_codec(), fc_codec()
    asm = FrameAssembler()
    times = [frame_time_us(k, 400) for k in range(50)]
    data = b"".join(b"".join(encode_sensor_frame(tx, t, FRAME)) for t in times)
    frames, _ = asm.feed(rx.parse(data))
    assert [f.t_us for f in frames] == times
    assert asm.ignored == 0


finite32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


@settings(max_examples=150, deadline=None, derandomize=True)
@given(t_us=st.integers(min_value=0, max_value=2**63 - 1),
       vals=st.lists(finite32, min_size=11, max_size=11),
       yaw=st.floats(min_value=-math.pi, max_value=math.pi))
def test_property_frame_round_trip(t_us, vals, yaw):
    frame = tuple(vals[:8]) + (yaw,) + tuple(vals[8:])
    tx, rx = sim_codec(), fc_codec()
    asm = FrameAssembler()
    frames, _ = asm.feed(rx.parse(b"".join(encode_sensor_frame(tx, t_us, frame))))
    assert len(frames) == 1
    got = frames[0]
    assert got.t_us == t_us
    for i in range(12):
        if i == 8:
            assert angle_diff(got.frame[i], yaw) <= 1e-6
            assert -math.pi <= got.frame[i] < math.pi
        else:
            assert got.frame[i] == frame[i]          # float32 values survive exactly (signs included)
    assert rx.bad_data == 0


def test_frame_is_finite():
    assert frame_is_finite(FRAME)
    assert not frame_is_finite(FRAME[:3] + (math.nan,) + FRAME[4:])
    assert not frame_is_finite(FRAME[:3] + (-math.inf,) + FRAME[4:])


# --- codec -----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("ids", [(0, 1), (256, 1), (1, -1), (1, 256)])
def test_codec_rejects_bad_ids(ids):
    with pytest.raises(ValueError):
        Codec(*ids)


def test_codec_sequence_numbers_increase_and_wrap():
    tx, rx = Codec(7, 3), fc_codec()
    seqs = []
    for i in range(260):
        (m,) = rx.parse(encode_servo_output(tx, i, [1500] * 6))
        seqs.append(m.get_seq())
        assert sender(m) == (7, 3)
    assert seqs == [i & 255 for i in range(260)]


@pytest.mark.parametrize("index", [0, 5, 12, 30, -1])
def test_parse_corrupted_byte_counts_bad_data(index):
    tx, rx = sim_codec(), fc_codec()
    buf = bytearray(encode_sensor_frame(tx, 1_000_000, FRAME)[1])
    buf[index] ^= 0xFF
    assert rx.parse(bytes(buf)) == []
    assert rx.bad_data >= 1


def test_parse_recovers_after_corrupted_message():
    tx, rx = sim_codec(), fc_codec()
    _, att_b, pos_b = encode_sensor_frame(tx, 1_000_000, FRAME)
    bad = bytearray(att_b)
    bad[20] ^= 0x55
    msgs = rx.parse(bytes(bad) + pos_b)
    assert [m.get_type() for m in msgs] == ["LOCAL_POSITION_NED"]
    assert rx.bad_data >= 1
    assert rx.parse(b"") == []


# --- motor answers ---------------------------------------------------------------------------------------

def servo_msg(time_usec, pwm, port=0):
    tx, rx = fc_codec(), sim_codec()
    msg = mavlink.MAVLink_servo_output_raw_message(time_usec, port, *pwm, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    (m,) = rx.parse(tx.pack(msg))
    return m


def hil_msg(time_usec, controls):
    tx, rx = fc_codec(), sim_codec()
    c = list(controls) + [0.0] * (16 - len(controls))
    (m,) = rx.parse(tx.pack(mavlink.MAVLink_hil_actuator_controls_message(time_usec, c, 0, 0)))
    return m


def test_servo_output_round_trip():
    tx, rx = fc_codec(), sim_codec()
    pwm = [1000, 1200, 1400, 1600, 1800, 2000]
    (m,) = rx.parse(encode_servo_output(tx, 2**32 + 12_345, pwm))
    assert m.get_type() == "SERVO_OUTPUT_RAW" and m.port == 0 and m.time_usec == 12_345
    ans = decode_motor_answer(m)
    assert ans == MotorAnswer(12_345, tuple(pwm), False)
    assert echo_age_us(2**32 + 12_345, ans) == 0


def test_servo_output_zero_means_pwm_min():
    ans = decode_motor_answer(servo_msg(5, [0, 1500, 0, 1500, 0, 1500]))
    assert ans.pwm_us == (1000, 1500, 1000, 1500, 1000, 1500)
    ans = decode_motor_answer(servo_msg(5, [0] * 6), pwm_min_us=1100, pwm_max_us=1900)
    assert ans.pwm_us == (1100,) * 6


@pytest.mark.parametrize("bad", [3000, 100, 799, 2201, 65535, 1])
def test_servo_output_out_of_range_rejected(bad):
    assert decode_motor_answer(servo_msg(5, [1500, 1500, bad, 1500, 1500, 1500])) is None


def test_servo_output_valid_range_edges_accepted():
    ans = decode_motor_answer(servo_msg(5, [800, 2200, 800, 2200, 1000, 2000]))
    assert ans is not None and ans.pwm_us == (800, 2200, 800, 2200, 1000, 2000)


@pytest.mark.parametrize("port", [1, 2, 255])
def test_servo_output_other_port_rejected(port):
    assert decode_motor_answer(servo_msg(5, [1500] * 6, port=port)) is None


def test_hil_actuator_controls_maps_to_pwm():
    m = hil_msg(2**40 + 9, [0.0, 0.25, 0.5, 0.75, 1.0, 0.1, math.nan, 5.0])   # channels 7.. are ignored
    ans = decode_motor_answer(m)
    assert ans == MotorAnswer(2**40 + 9, (1000, 1250, 1500, 1750, 2000, 1100), True)
    assert all(type(p) is int for p in ans.pwm_us)
    ans = decode_motor_answer(m, pwm_min_us=1100, pwm_max_us=1900)
    assert ans.pwm_us == (1100, 1300, 1500, 1700, 1900, 1180)


def test_hil_actuator_controls_clamps_small_excursions():
    ans = decode_motor_answer(hil_msg(1, [-0.005, 1.005, 0.5, 0.5, 0.5, 0.5]))
    assert ans.pwm_us[:2] == (1000, 2000)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, -0.5, 1.5])
def test_hil_actuator_controls_rejects_nan_and_out_of_range(bad):
    assert decode_motor_answer(hil_msg(1, [0.5, 0.5, 0.5, bad, 0.5, 0.5])) is None


def test_decode_motor_answer_ignores_other_messages():
    tx, rx = sim_codec(), fc_codec()
    msgs = rx.parse(b"".join(encode_sensor_frame(tx, 0, FRAME)))
    assert all(decode_motor_answer(m) is None for m in msgs)


# --- echo age --------------------------------------------------------------------------------------------

def servo_answer(sent_frame_t_us: int) -> MotorAnswer:
    tx, rx = fc_codec(), sim_codec()
    (m,) = rx.parse(encode_servo_output(tx, sent_frame_t_us, [1500] * 6))
    return decode_motor_answer(m)


def test_echo_age_servo_output():
    assert echo_age_us(10_000, servo_answer(10_000)) == 0
    assert echo_age_us(10_000, servo_answer(7_500)) == 2_500       # an older frame
    assert echo_age_us(10_000, servo_answer(12_500)) == -2_500     # a frame not yet sent


def test_echo_age_across_32_bit_wrap():
    assert servo_answer(2**32 + 500).echo_us == 500
    assert echo_age_us(2**32 + 500, MotorAnswer(500, (1500,) * 6, False)) == 0
    assert echo_age_us(2**32 + 500, servo_answer(2**32 - 500)) == 1_000
    assert echo_age_us(2**32 - 500, servo_answer(2**32 + 500)) == -1_000
    assert echo_age_us(3 * 2**32 + 2_500, servo_answer(3 * 2**32)) == 2_500


def test_echo_age_exact_answer():
    ans = MotorAnswer(2**33 + 10, (1500,) * 6, True)
    assert echo_age_us(2**33 + 10, ans) == 0
    assert echo_age_us(2**33 + 2_510, ans) == 2_500
    assert echo_age_us(10, ans) == 10 - (2**33 + 10)              # no modulus for the 64-bit echo


@settings(max_examples=200, deadline=None, derandomize=True)
@given(sent=st.integers(min_value=0, max_value=2**62),
       age=st.integers(min_value=-(2**31) + 1, max_value=2**31 - 1))
def test_property_echo_age(sent, age):
    answered = sent - age
    if answered < 0:
        answered += ECHO_MODULUS * (1 + (-answered) // ECHO_MODULUS)   # any frame congruent mod 2**32
    ans = MotorAnswer(answered & 0xFFFFFFFF, (1500,) * 6, False)
    assert echo_age_us(sent, ans) == age
    if sent - age >= 0:
        assert echo_age_us(sent, MotorAnswer(sent - age, (1500,) * 6, True)) == age


# --- frame times -----------------------------------------------------------------------------------------

def test_frame_time_us_400_hz_exact():
    for k in list(range(2000)) + [10**6, 10**9, 3 * 10**9 + 1]:
        assert frame_time_us(k, 400) == 2500 * k
        assert frame_time_us(k, 400.0) == 2500 * k
        assert type(frame_time_us(k, 400)) is int


def test_frame_time_us_300_hz_monotonic():
    times = [frame_time_us(k, 300) for k in range(30_001)]
    assert times[0] == 0 and times[300] == 1_000_000 and times[30_000] == 100_000_000
    steps = {b - a for a, b in zip(times, times[1:])}
    assert steps <= {3333, 3334}
    assert all(abs(t - k * 1_000_000 / 300) <= 0.5 for k, t in enumerate(times))


@settings(max_examples=100, deadline=None, derandomize=True)
@given(k=st.integers(min_value=0, max_value=10**10), rate=st.sampled_from([50, 100, 250, 300, 333, 400, 1000]))
def test_property_frame_time_monotonic(k, rate):
    assert frame_time_us(k + 1, rate) > frame_time_us(k, rate)
    assert abs(frame_time_us(k, rate) - k * 1_000_000 / rate) <= 1


# --- endpoints -------------------------------------------------------------------------------------------

@pytest.mark.parametrize("n", [0, 1, 7, MAX_INSTANCE])
def test_instance_ports_and_system_id(n):
    inst = Instance(n)
    assert inst.system_id == n + 1
    assert inst.port(5760) == 5760 + 10 * n
    assert inst.fc_sim_addr == (LOOPBACK, FC_SIM_PORT + 10 * n)
    assert inst.sim_addr == (LOOPBACK, SIM_PORT + 10 * n)
    assert inst.gcs_udp_addr == (LOOPBACK, GCS_UDP_PORT + 10 * n)
    assert 1 <= inst.system_id <= 255


def test_instance_defaults():
    assert Instance() == Instance(0)
    assert Instance().fc_sim_addr == ("127.0.0.1", 9002)
    assert Instance().sim_addr == ("127.0.0.1", 9003)
    assert Instance().gcs_udp_addr == ("127.0.0.1", 14550)


@pytest.mark.parametrize("n", [255, -1, 1000])
def test_instance_out_of_range(n):
    with pytest.raises(ValueError):
        Instance(n)


@pytest.mark.parametrize(("text", "want"), [
    ("10.0.0.2:14550", ("10.0.0.2", 14550)),
    ("localhost:5760", ("localhost", 5760)),
    (":9002", (LOOPBACK, 9002)),
    ("9002", (LOOPBACK, 9002)),
    ("  9003 ", (LOOPBACK, 9003)),
    ("[::1]:14550", ("::1", 14550)),
    ("host:1", ("host", 1)),
    ("host:65535", ("host", 65535)),
])
def test_parse_addr_accepts(text, want):
    assert parse_addr(text) == want


def test_parse_addr_default_host_and_format():
    assert parse_addr(":14550", default_host="0.0.0.0") == ("0.0.0.0", 14550)
    assert parse_addr("14550", default_host="0.0.0.0") == ("0.0.0.0", 14550)
    assert format_addr(parse_addr("1.2.3.4:5")) == "1.2.3.4:5"


@pytest.mark.parametrize("text", ["", ":", "garbage", "host:", "host:port", "1.2.3.4:12.5", "0", ":0", "h:0",
                                  "70000", "h:70000", "65536", "-1", "h:-5"])
def test_parse_addr_rejects(text):
    with pytest.raises(ValueError):
        parse_addr(text)


def test_udp_link_loopback_datagram():
    a = UdpLink(("127.0.0.1", 0), what="a")
    b = UdpLink(("127.0.0.1", 0), peer=None, what="b")
    try:
        a.peer = b.local
        tx, rx = sim_codec(), fc_codec()
        a.send(b"".join(encode_sensor_frame(tx, 2_500, FRAME)))
        data = b.recv(5.0)
        assert data is not None and b.last_sender == a.local
        frames, _ = FrameAssembler().feed(rx.parse(data))
        assert [f.t_us for f in frames] == [2_500]
        assert b.drain() == []
        assert (a.datagrams_out, b.datagrams_in) == (1, 1)
    finally:
        a.close()
        b.close()


# --- config overrides ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Inner:
    gain: float = 1.0
    count: int = 3
    name: str = "smc"
    on: bool = False
    limits: tuple[float, float] = (0.0, 1.0)

    def __post_init__(self) -> None:
        if self.gain < 0:
            raise ValueError("gain must be >= 0")


@dataclass(frozen=True)
class Outer:
    rate_hz: float = 400.0
    inner: Inner = field(default_factory=Inner)


@pytest.mark.parametrize(("text", "want"), [
    ("section.key=4.0", (["section", "key"], 4.0)),
    ("a.b = 4", (["a", "b"], 4)),
    ("a.b=true", (["a", "b"], True)),
    ("a.b=[1, 2]", (["a", "b"], [1, 2])),
    ("a.b=\"quoted = text\"", (["a", "b"], "quoted = text")),
    ("a.b=smc", (["a", "b"], "smc")),
    ("key=-2.5e3", (["key"], -2500.0)),
    ("a.b.c=1", (["a", "b", "c"], 1)),
])
def test_parse_override(text, want):
    assert parse_override(text) == want


@pytest.mark.parametrize("text", ["no_equals", "=5", " = 5", ".=1", ""])
def test_parse_override_rejects(text):
    with pytest.raises(ConfigError):
        parse_override(text)


def test_apply_overrides():
    obj = Outer()
    new = apply_overrides(obj, ["rate_hz=300", "inner.gain=2.5", "inner.name=pid", "inner.on=true",
                                "inner.limits=[-1, 2]", "inner.count=7"])
    assert new == Outer(300.0, Inner(2.5, 7, "pid", True, (-1.0, 2.0)))
    assert type(new.rate_hz) is float and type(new.inner.limits) is tuple
    assert obj == Outer()                       # the original is untouched
    assert apply_overrides(obj, []) is obj


def test_apply_overrides_later_wins():
    assert apply_overrides(Outer(), ["rate_hz=100", "rate_hz=200"]).rate_hz == 200.0


@pytest.mark.parametrize("text", [
    "nope=1",                  # unknown key
    "inner.nope=1",            # unknown nested key
    "rate_hz.x=1",             # not a section
    "nope.gain=1",             # unknown section
    "rate_hz=fast",            # a string for a float
    "rate_hz=true",            # a bool is not a number
    "inner.count=1.5",         # a float for an int
    "inner.on=1",              # an int for a bool
    "inner.limits=[1, 2, 3]",  # wrong length
    "inner.gain=-1",           # the dataclass's own validation
    "inner=5",                 # a section replaced by a value
    "garbage",
])
def test_apply_overrides_rejects(text):
    with pytest.raises(ConfigError):
        apply_overrides(Outer(), [text])


def test_apply_overrides_on_vehicle_params():
    v = apply_overrides(VehicleParams(), ["body.mass_kg=2", "esc.pwm_min_us=1100"])
    assert v.body.mass_kg == 2.0 and v.esc.pwm_min_us == 1100
    assert v.rotors == VehicleParams().rotors
    with pytest.raises(ConfigError):
        apply_overrides(VehicleParams(), ["body.mass_kg=-1"])


# --- logs ------------------------------------------------------------------------------------------------

def read_tlog(path):
    conn = mavutil.mavlink_connection(str(path))
    out = []
    try:
        while True:
            m = conn.recv_match()
            if m is None:
                return out
            out.append(m)
    finally:
        conn.close()


def test_tlog_readable_by_pymavlink_with_timestamps(tmp_path):
    path = tmp_path / "sub" / "sim.tlog"
    tx, fc = sim_codec(), fc_codec()
    w = TlogWriter(path)
    t0 = 1_700_000_000_123_456
    bufs = encode_sensor_frame(tx, 2**32 + 1_234_567, FRAME)
    for i, b in enumerate(bufs):
        w.write(b, t0 + i)
    w.write(encode_servo_output(fc, 2**32 + 1_234_567, [1100, 1200, 1300, 1400, 1500, 1600]), t0 + 2_500_001)
    before = time.time()
    w.write_many(encode_sensor_frame(tx, 5_000, FRAME))
    w.write(encode_servo_output(fc, 5_000, [1500] * 6))
    after = time.time()
    w.maybe_flush()
    w.close()
    w.close()                                   # idempotent
    assert w.messages == 8

    msgs = read_tlog(path)
    assert [m.get_type() for m in msgs] == ["SYSTEM_TIME", "ATTITUDE", "LOCAL_POSITION_NED", "SERVO_OUTPUT_RAW",
                                            "SYSTEM_TIME", "ATTITUDE", "LOCAL_POSITION_NED", "SERVO_OUTPUT_RAW"]
    stamps = [m._timestamp for m in msgs]
    for i in range(3):
        assert stamps[i] == pytest.approx((t0 + i) * 1e-6, abs=2e-6)
    assert stamps[3] == pytest.approx((t0 + 2_500_001) * 1e-6, abs=2e-6)
    assert stamps[4] == stamps[5] == stamps[6]              # write_many: one stamp for the datagram
    for s in stamps[4:]:
        assert before - 60 <= s <= after + 60                # default stamp: now (generous: wall clock)
    assert msgs[0].time_unix_usec == 2**32 + 1_234_567
    assert msgs[3].servo3_raw == 1300 and sender(msgs[3]) == (1, FC_COMPONENT_ID)

    raw = path.read_bytes()
    assert struct.unpack(">Q", raw[:8])[0] == t0           # big-endian uint64 Unix us before each message
    assert raw[8:8 + len(bufs[0])] == bufs[0]


def test_state_log_round_trip_bit_exact(tmp_path):
    path = tmp_path / "deep" / "sim_states.f64"
    rng = np.random.default_rng(1234)
    rows = rng.standard_normal((257, len(STATE_COLUMNS))) * 10.0 ** rng.integers(-300, 300, (257, 13))
    rows[0] = [0.0, -0.0, math.nan, math.inf, -math.inf, 5e-324, 1 / 3, math.pi, -1e308, 2.0**-1074, 1e-310,
               1.0 + 2**-52, -7.0]
    log = StateLog(path)
    for r in rows[:100]:
        log.append(float(r[0]), tuple(float(v) for v in r[1:]))
    log.flush()
    mid = load_states(path)                  # flushed rows are readable while the log is still open
    assert mid.shape == (100, 13)
    for r in rows[100:]:
        log.append(float(r[0]), tuple(float(v) for v in r[1:]))
    log.maybe_flush()
    log.close()
    log.close()
    assert log.rows == 257
    got = load_states(path)
    assert got.shape == (257, 13) and got.dtype == np.float64
    assert got.tobytes() == rows.astype("<f8").tobytes()    # bit for bit, NaN and -0.0 included
    assert path.stat().st_size == 257 * 13 * 8


def test_load_states_drops_partial_row(tmp_path):
    path = tmp_path / "s.f64"
    data = np.arange(13 * 3 + 5, dtype="<f8")
    data.tofile(path)
    got = load_states(path)
    assert got.shape == (3, 13)
    assert np.array_equal(got.ravel(), data[:39])


def test_json_safe():
    data = {"a": math.nan, "b": [math.inf, -math.inf, 1.5, (2, math.nan)], 3: {"c": np.float64("nan")},
            "d": np.float32(2.5), "e": np.int64(7), "f": np.float32("nan"), "g": None, "h": "text", "i": True}
    assert json_safe(data) == {"a": None, "b": [None, None, 1.5, [2, None]], "3": {"c": None}, "d": 2.5, "e": 7,
                               "f": None, "g": None, "h": "text", "i": True}


def test_write_json_nan_to_null(tmp_path):
    path = tmp_path / "out" / "summary.json"
    write_json(path, {"settling_s": math.nan, "overshoot": [1.0, math.inf], "n": np.int64(3)})
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text

    def no_constants(name):
        raise AssertionError(f"non-JSON constant {name}")

    assert json.loads(text, parse_constant=no_constants) == {"settling_s": None, "overshoot": [1.0, None], "n": 3}
    assert [p.name for p in path.parent.iterdir()] == ["summary.json"]    # no temporary file left


def test_write_json_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "summary.json"
    write_json(path, {"run": 1})
    old_text = path.read_text()
    reader = open(path)                     # a reader that opened the old file keeps a whole old file
    try:
        seen = []
        real_replace = os.replace

        def checking_replace(src, dst):
            # at the moment of the swap the new file is complete and the old one untouched
            seen.append((json.loads(Path(src).read_text()), Path(dst).read_text()))
            return real_replace(src, dst)

        monkeypatch.setattr(logs.os, "replace", checking_replace)
        write_json(path, {"run": 2, "values": list(range(1000))})
        monkeypatch.undo()
        assert seen == [({"run": 2, "values": list(range(1000))}, old_text)]
        assert reader.read() == old_text
    finally:
        reader.close()
    assert json.loads(path.read_text())["run"] == 2


def test_write_json_failure_keeps_old_file(tmp_path):
    path = tmp_path / "summary.json"
    write_json(path, {"run": 1})
    with pytest.raises(TypeError):
        write_json(path, {"run": 2, "bad": object()})
    assert json.loads(path.read_text()) == {"run": 1}


# --- clocks ----------------------------------------------------------------------------------------------

class FakeTime:
    """A stand-in for the ``time`` module inside hexlink.clock: sleeping advances the clock."""

    def __init__(self, now: float = 100.0, allow_sleep: bool = True):
        self.now = now
        self.sleeps: list[float] = []
        self.allow_sleep = allow_sleep

    def monotonic(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        if not self.allow_sleep:
            raise AssertionError(f"slept {dt}")
        assert dt >= 0
        self.sleeps.append(dt)
        self.now += dt


@pytest.mark.parametrize("bad", [-1.0, math.inf, math.nan, -1e-9])
def test_pacer_rejects_bad_speedup(bad):
    with pytest.raises(ValueError):
        clock.Pacer(bad)


def test_pacer_speedup_zero_never_sleeps(monkeypatch):
    fake = FakeTime(allow_sleep=False)
    monkeypatch.setattr(clock, "time", fake)
    p = clock.Pacer(0)
    p.start(0.0)
    for k in range(10_000):
        p.wait(k * 0.0025)
    p.wait(1e9)
    assert p.resyncs == 0


def test_pacer_speedup_zero_never_sleeps_real_clock(monkeypatch):
    def no_sleep(dt):
        raise AssertionError(f"slept {dt}")

    monkeypatch.setattr(clock.time, "sleep", no_sleep)
    p = clock.Pacer(0.0)
    for k in range(20_000):
        p.wait(k * 1.0)                       # 20000 s of simulated time, no wall time to wait for


def test_pacer_paces_at_speedup(monkeypatch):
    fake = FakeTime()
    monkeypatch.setattr(clock, "time", fake)
    p = clock.Pacer(2.0)
    p.wait(10.0)                              # the first wait starts the schedule
    assert fake.sleeps == []
    p.wait(11.0)                              # 1 s of simulated time = 0.5 s of wall time at 2x
    assert fake.sleeps == [pytest.approx(0.5)]
    fake.now += 0.25                          # work took half of the next period
    p.wait(11.5)                              # exactly on schedule: nothing to wait for
    assert len(fake.sleeps) == 1
    fake.now += 0.1                           # a bit behind, not a stall: no sleep, no resync
    n = len(fake.sleeps)
    p.wait(11.6)
    assert len(fake.sleeps) == n and p.resyncs == 0


def test_pacer_resyncs_after_stall(monkeypatch):
    fake = FakeTime()
    monkeypatch.setattr(clock, "time", fake)
    p = clock.Pacer(1.0)
    p.start(0.0)
    fake.now += 5.0                           # a 5 s stall
    p.wait(1.0)
    assert p.resyncs == 1 and fake.sleeps == []
    p.wait(1.5)                               # the schedule restarted from the stall: 0.5 s to wait
    assert fake.sleeps == [pytest.approx(0.5)]


def test_deadline_loop_overrun_skips_fake_clock(monkeypatch):
    fake = FakeTime(now=0.0)
    monkeypatch.setattr(clock, "time", fake)
    period = 0.125
    loop = clock.DeadlineLoop(period)
    assert loop.wait() == 0 and fake.sleeps == []
    assert loop.wait() == 1 and fake.sleeps == [0.125]
    fake.now += 3.5 * period                  # work 3.5 periods long after tick 1
    assert loop.wait() == 4                   # ticks 2 and 3 are skipped, tick 4 started half a period late
    assert (loop.overruns, loop.skipped) == (1, 2)
    assert loop.lateness_s[-1] == pytest.approx(0.5 * period)
    n = len(fake.sleeps)
    assert loop.wait() == 5                   # no burst: tick 5 waits for its own deadline
    assert len(fake.sleeps) == n + 1 and fake.now == pytest.approx(loop.now_tick_time(5))
    assert (loop.overruns, loop.skipped) == (1, 2)
    fake.now += 1.5 * period                  # tick 6 half a period late, less than a period: not an overrun
    assert loop.wait() == 6
    assert (loop.overruns, loop.skipped) == (1, 2)
    assert loop.lateness_s[-1] == pytest.approx(0.5 * period)


def test_deadline_loop_overrun_real_clock():
    period = 0.01
    loop = clock.DeadlineLoop(period)
    ticks = [loop.wait() for _ in range(3)]
    assert ticks == [0, 1, 2] or loop.overruns > 0          # a noisy VM may itself overrun
    before = loop.overruns, loop.skipped
    k_before = ticks[-1]
    time.sleep(6 * period)                   # work longer than a period inside the loop
    k = loop.wait()
    assert loop.overruns >= before[0] + 1
    assert loop.skipped >= before[1] + 4
    assert k >= k_before + 5                 # missed ticks skipped, not run in a burst
    assert loop.now_tick_time(k) <= time.monotonic()
    assert -1e-9 <= loop.lateness_s[-1] <= period + 1e-9
    k2 = loop.wait()
    assert k2 > k
    assert len(loop.lateness_s) == len(ticks) + 2
    assert all(late >= -1e-3 for late in loop.lateness_s)
