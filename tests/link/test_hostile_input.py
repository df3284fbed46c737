"""Property tests: no datagram, however hostile, makes the link layer raise or take junk for a frame.

Random bytes reach only the parser's outer checks; the well-formed frames with hostile fields that
``hexlink.testing.junk`` builds (right CRC, wrong content) reach its inner paths and the frame assembly."""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink.link.state import SensorFrame
from hexlink.link.wire import (
    FC_COMPONENT_ID,
    FRAME_LIMITS,
    PWM_VALID_US,
    SIM_COMPONENT_ID,
    Codec,
    FrameAssembler,
    decode_motor_answer,
    encode_sensor_frame,
    frame_is_believable,
)
from hexlink.testing.junk import KINDS, Junk
from hexlink.testing.strategies import SIM_LINK_TO_FC, SIM_LINK_TO_SIM, datagrams, motor_answers, sensor_frames

FAST = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _receive(data: bytes, codec: Codec, asm: FrameAssembler) -> list:
    frames, others = asm.feed([m for m in codec.parse(data) if m.get_srcSystem() == codec.system_id])
    for m in others:
        decode_motor_answer(m)
    return [f for f in frames if frame_is_believable(f.frame)]


@FAST
@given(st.binary(max_size=600))
def test_random_bytes_never_raise_and_are_never_a_frame(data):
    codec, asm = Codec(1, FC_COMPONENT_ID, mavlink2_only=True), FrameAssembler()
    assert _receive(data, codec, asm) == []


@FAST
@given(seed=st.integers(0, 2**32 - 1), kind=st.sampled_from(KINDS))
def test_hostile_datagrams_never_raise(seed, kind):
    junk = Junk(7, seed)
    codec, asm = Codec(7, FC_COMPONENT_ID, mavlink2_only=True), FrameAssembler()
    frames = _receive(junk.datagram(kind), codec, asm)
    for f in frames:                      # only a damaged copy of a real frame can still hold one
        assert kind in ("bit_flip", "spliced", "hostile_frame") and frame_is_believable(f.frame)
    if kind in ("foreign_system", "mavlink1", "unknown_id", "random_bytes", "truncated", "absurd_answer"):
        assert frames == []


@FAST
@given(datagrams(7, SIM_LINK_TO_FC, sensor_frames(7)))
def test_any_dialect_message_with_a_valid_crc_is_a_believable_frame_of_ours_or_nothing(data):
    """Whole-dialect frames with hostile payloads and right CRCs, damaged and concatenated: what passes is a
    believable frame from our own system id, and nothing else."""
    codec, asm = Codec(7, FC_COMPONENT_ID, mavlink2_only=True), FrameAssembler()
    for f in _receive(data, codec, asm):
        assert isinstance(f.frame, SensorFrame) and frame_is_believable(f.frame)


@FAST
@given(st.one_of(datagrams(7, SIM_LINK_TO_FC, sensor_frames(7)), st.binary(max_size=600)))
def test_a_datagram_that_yields_no_message_is_counted_as_rejected(data):
    """Nothing vanishes uncounted: a non-empty datagram the parser takes no message from is in ``rejected``."""
    codec = Codec(7, FC_COMPONENT_ID, mavlink2_only=True)
    assert not data or codec.parse(data) or codec.rejected > 0


@FAST
@given(datagrams(7, SIM_LINK_TO_SIM, motor_answers(7)))
def test_any_datagram_at_the_simulator_is_six_pwms_in_range_or_nothing(data):
    for m in Codec(7, SIM_COMPONENT_ID, mavlink2_only=True).parse(data):
        ans = decode_motor_answer(m) if m.get_srcSystem() == 7 else None
        if ans is not None:
            assert len(ans.pwm_us) == 6 and all(PWM_VALID_US[0] <= p <= PWM_VALID_US[1] for p in ans.pwm_us)


hostile = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1e38, -1e38, 3.4e38]))


@FAST
@given(st.lists(hostile, min_size=12, max_size=12), st.integers(0, 2**63))
def test_a_frame_with_hostile_fields_is_refused_unless_believable(values, t_us):
    """Any 12 values that pack as float32: the frame is assembled, and passes only inside the envelope."""
    values = [v if not math.isfinite(v) or abs(v) < 3.4e38 else math.copysign(3.4e38, v) for v in values]
    tx, rx = Codec(3, SIM_COMPONENT_ID), Codec(3, FC_COMPONENT_ID, mavlink2_only=True)
    frames, _ = FrameAssembler().feed(rx.parse(b"".join(encode_sensor_frame(tx, t_us, values))))
    assert len(frames) == 1
    f = frames[0].frame
    assert isinstance(f, SensorFrame)
    assert frame_is_believable(f) == all(math.isfinite(v) and -lim <= v <= lim for v, lim in zip(f, FRAME_LIMITS))


@FAST
@given(pwm=st.lists(st.integers(0, 65535), min_size=16, max_size=16), port=st.integers(0, 255),
       echo=st.integers(0, 2**32 - 1))
def test_any_servo_output_raw_decodes_to_a_pwm_in_range_or_nothing(pwm, port, echo):
    tx, rx = Codec(1, FC_COMPONENT_ID), Codec(1, SIM_COMPONENT_ID)
    (m,) = rx.parse(tx.pack(mavlink.MAVLink_servo_output_raw_message(echo, port, *pwm)))
    ans = decode_motor_answer(m)
    if ans is not None:
        assert port == 0 and all(800 <= p <= 2200 for p in ans.pwm_us)


@FAST
@given(controls=st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=16, max_size=16))
def test_any_hil_actuator_controls_decodes_to_a_pwm_in_range_or_nothing(controls):
    tx, rx = Codec(1, FC_COMPONENT_ID), Codec(1, SIM_COMPONENT_ID)
    (m,) = rx.parse(tx.pack(mavlink.MAVLink_hil_actuator_controls_message(5, controls, 0, 0)))
    ans = decode_motor_answer(m)
    if ans is not None:
        assert all(1000 <= p <= 2000 for p in ans.pwm_us)


def test_nothing_carries_over_between_datagrams():
    """Half a message at the end of one datagram never completes with the start of the next."""
    tx, rx = Codec(1, SIM_COMPONENT_ID), Codec(1, FC_COMPONENT_ID)
    bufs = encode_sensor_frame(tx, 2500, SensorFrame(*([0.5] * 12)))
    data = b"".join(bufs)
    ends = [sum(len(b) for b in bufs[:i + 1]) for i in range(len(bufs))]
    starts = [0] + ends[:-1]
    for cut in range(1, len(data)):
        whole_before = sum(e <= cut for e in ends)
        whole_after = sum(s >= cut for s in starts)
        assert len(rx.parse(data[:cut])) == whole_before
        assert len(rx.parse(data[cut:])) == whole_after            # the message cut in two is lost, not mended
    assert len(rx.parse(data)) == 3
