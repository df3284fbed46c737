"""The sim link's MAVLink layer (hexlink.link.wire): sensor frames, frame assembly, the codec, motor answers,
echo age and frame times."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink.link.state import SensorFrame
from hexlink.link.wire import (
    ECHO_MODULUS,
    FC_COMPONENT_ID,
    SIM_COMPONENT_ID,
    STATUSTEXT_BYTES,
    Codec,
    FrameAssembler,
    MotorAnswer,
    StampedFrame,
    TextAssembler,
    decode_motor_answer,
    echo_age_us,
    encode_sensor_frame,
    encode_servo_output,
    frame_is_finite,
    frame_time_us,
    sender,
    statustexts,
)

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


def round_trip(t_us: int, frame, split: bool = False) -> tuple[list[StampedFrame], FrameAssembler]:
    tx, rx = sim_codec(), fc_codec()
    bufs = encode_sensor_frame(tx, t_us, frame)
    asm = FrameAssembler()
    frames: list[StampedFrame] = []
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


@pytest.mark.parametrize("t_us", [0, 2500, 1_234_567, 2**32 - 1, 2**32, 2**32 + 123_457,
                                  5 * 2**32 * 1000 + 7, 2**53 + 3])
def test_sensor_frame_round_trip_exact_time(t_us):
    frames, asm = round_trip(t_us, FRAME)
    assert len(frames) == 1
    got = frames[0]
    assert isinstance(got, StampedFrame) and isinstance(got.frame, SensorFrame)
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


def test_a_frame_is_whole_within_one_datagram():
    """A frame's messages split over datagrams never assemble (no datagram completes another's frame), and
    a datagram cut at arbitrary byte boundaries gives no message at all: nothing carries over between them."""
    frames, asm = round_trip(7_777_777, FRAME, split=True)
    assert frames == [] and asm.ignored == 2                 # ATTITUDE and LOCAL_POSITION_NED, each alone
    tx, rx = sim_codec(), fc_codec()
    data = b"".join(encode_sensor_frame(tx, 7_777_777, FRAME))
    asm = FrameAssembler()
    out = []
    for i in range(0, len(data), 7):
        got, others = asm.feed(rx.parse(data[i:i + 7]))
        assert others == []
        out += got
    assert out == [] and rx.bad_data > 0
    whole, _ = asm.feed(rx.parse(data))                     # the same bytes in one datagram: one frame
    assert len(whole) == 1 and whole[0].t_us == 7_777_777
    assert_frame_close(whole[0].frame, FRAME)


@pytest.mark.parametrize("order", [(0, 2, 1), (2, 0, 1), (2, 1, 0), (1, 2, 0), (0, 1, 2)])
def test_assembles_in_any_message_order_with_system_time_first_or_not(order):
    tx, rx = sim_codec(), fc_codec()
    t_us = 3_000_001
    bufs = encode_sensor_frame(tx, t_us, FRAME)
    asm = FrameAssembler()
    frames, _ = asm.feed(rx.parse(b"".join(bufs[i] for i in order)))        # one datagram, any order
    assert len(frames) == 1
    assert_frame_close(frames[0].frame, FRAME)
    system_time_before_frame = order.index(0) < max(order.index(1), order.index(2))
    # exact microseconds when SYSTEM_TIME came first, else time_boot_ms * 1000
    assert frames[0].t_us == (t_us if system_time_before_frame else 3_000_000)


def test_local_position_before_attitude_assembles():
    tx, rx = sim_codec(), fc_codec()
    st_b, att_b, pos_b = encode_sensor_frame(tx, 42_500, FRAME)
    frames, others = FrameAssembler().feed(rx.parse(st_b + pos_b + att_b))
    assert others == [] and len(frames) == 1 and frames[0].t_us == 42_500


def test_mismatched_time_boot_ms_does_not_assemble():
    rx = fc_codec()
    tx = sim_codec()
    att = tx.pack(mavlink.MAVLink_attitude_message(10, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
    pos = tx.pack(mavlink.MAVLink_local_position_ned_message(11, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0))
    att11 = tx.pack(mavlink.MAVLink_attitude_message(11, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
    asm = FrameAssembler()
    frames, _ = asm.feed(rx.parse(att + pos))
    assert frames == [] and asm.ignored == 2       # the older one dropped, the newer one left alone at the end
    # within one datagram the newer (pos, 11) is kept: its own ATTITUDE completes frame 11
    frames, _ = asm.feed(rx.parse(att + pos + att11))
    assert [f.t_us for f in frames] == [11_000]


def test_mismatch_keeps_newer_across_ms_wrap():
    rx, tx = fc_codec(), sim_codec()
    pos_old = tx.pack(mavlink.MAVLink_local_position_ned_message(0xFFFFFFFF, 1, 2, 3, 0, 0, 0))
    att_new = tx.pack(mavlink.MAVLink_attitude_message(0, 0.1, 0.2, 0.3, 0, 0, 0))
    pos_new = tx.pack(mavlink.MAVLink_local_position_ned_message(0, 1, 2, 3, 0, 0, 0))
    frames, _ = FrameAssembler().feed(rx.parse(pos_old + att_new + pos_new))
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


# --- long STATUSTEXTs: chunks ----------------------------------------------------------------------------

def _through_the_wire(msgs) -> list:
    tx, rx = Codec(7, FC_COMPONENT_ID), Codec(255, 190)
    return [m for msg in msgs for m in rx.parse(tx.pack(msg))]


@pytest.mark.parametrize("n", [0, 1, 49, 50, 51, 99, 100, 101, 150, 333])
def test_a_text_of_any_length_arrives_whole(n):
    text = "".join(chr(ord("a") + i % 26) for i in range(n))
    msgs = _through_the_wire(statustexts(4, text, 77))
    if n <= STATUSTEXT_BYTES:
        assert len(msgs) == 1 and msgs[0].id == 0
    else:
        assert {m.id for m in msgs} == {77} and [m.chunk_seq for m in msgs] == list(range(len(msgs)))
        assert all(len(m.text) == STATUSTEXT_BYTES for m in msgs[:-1]) and len(msgs[-1].text) < STATUSTEXT_BYTES
    asm = TextAssembler()
    assert [t for t in map(asm.feed, msgs) if t is not None] == [text] and not asm.parts


def test_a_lost_chunk_leaves_its_place_out_and_unfinished_texts_are_bounded():
    msgs = _through_the_wire(statustexts(4, "x" * 50 + "y" * 50 + "z" * 10, 5))
    asm = TextAssembler(pending=3)
    assert [asm.feed(m) for m in (msgs[0], msgs[2])] == [None, "x" * 50 + "z" * 10]
    for i in range(10):                                   # first chunks whose ends never come
        asm.feed(_through_the_wire(statustexts(4, "w" * 60, 100 + i))[0])
    assert len(asm.parts) == 3
