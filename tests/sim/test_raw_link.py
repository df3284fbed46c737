"""`--sensors raw` on hexlink's sim link: per frame, SYSTEM_TIME, the HIL_SENSORs and HIL_GPSes delivered, the
truth; each sensor at its rate and latency, in simulated time (exact)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_model.raw_frames import AT_REST, RawFrameAssembler
from hexlink.link.clock import StopFlag
from hexlink.link.frames import quat_nwu_to_ned
from hexlink.link.raw_sensors import (
    ACCEL,
    BARO,
    GYRO,
    MAG,
    ImuSample,
    decode_hil_gps,
    decode_hil_sensor,
    decode_hil_state_quaternion,
    encode_hil_sensor,
)
from hexlink.link.wire import Codec, encode_system_time
from sim.links.mavlink import MavlinkLink
from sim.options import SimOptions
from sim.params import load_vehicle
from sim.serve import Session

TICKS = 800                     # 2 s at 400 Hz


@pytest.fixture
def fly(free_instance):
    """``fly(ticks, **sim options)``: the sim link's frames of a vehicle on the ground, motors off (its socket on a
    free instance's loopback ports; nothing is sent)."""
    return lambda ticks=TICKS, **kw: _fly(free_instance(), ticks, **kw)


def _fly(instance: int, ticks: int, **kw):
    link = Session(SimOptions(instance=instance, **kw), StopFlag()).open(MavlinkLink)
    rx = Codec(9, 1)
    out = []
    try:
        for _ in range(ticks):
            msgs = rx.parse(link._frame_datagram(link.ticks * 2500))
            out.append((link.sim.t, link.sim.quaternion(), msgs))
            link._advance_tick()
    finally:
        link.close()
    assert rx.rejected == 0
    return out


def test_each_frame_starts_with_its_time_and_has_the_truth_before_the_imu(fly):
    for t, q, msgs in fly(40, sensors="raw"):
        kinds = [m.get_type() for m in msgs]
        assert kinds[0] == "SYSTEM_TIME" and msgs[0].time_unix_usec == round(t * 1e6)
        assert kinds.count("HIL_STATE_QUATERNION") == 1 and "HIL_SENSOR" in kinds
        assert kinds.index("HIL_STATE_QUATERNION") < kinds.index("HIL_SENSOR")      # the IMU runs PX4's step
        truth = decode_hil_state_quaternion(next(m for m in msgs if m.get_type() == "HIL_STATE_QUATERNION"))
        assert truth.t_us == round(t * 1e6)
        assert truth.quat == pytest.approx(quat_nwu_to_ned(q), abs=1e-6)
        assert truth.accel[2] == pytest.approx(-9.81, abs=0.05)        # at rest: the ground holds it up


def test_each_sensor_comes_at_its_rate_and_after_its_latency(fly):
    p = load_vehicle().sensors
    frames = fly(sensors="raw")
    sensors = [(t, decode_hil_sensor(m)) for t, _, msgs in frames for m in msgs if m.get_type() == "HIL_SENSOR"]
    gps = [(t, decode_hil_gps(m)) for t, _, msgs in frames for m in msgs if m.get_type() == "HIL_GPS"]
    seconds = TICKS / 400.0
    imu = [s for _, s in sensors if s.updated & ACCEL]
    assert len(imu) == round(seconds * p.imu.rate_hz)
    assert all(s.updated & GYRO for s in imu)
    assert sum(1 for _, s in sensors if s.updated & MAG) == round(seconds * p.mag.rate_hz)
    assert sum(1 for _, s in sensors if s.updated & BARO) == round(seconds * p.baro.rate_hz)
    # the GPS: a fix every 1 / rate, each sent latency_s after its time (the frame after it fell due)
    assert [g.t_us for _, g in gps] == [round(k * 1e6 / p.gps.rate_hz) for k in range(len(gps))]
    for sent_t, g in gps:
        assert sent_t - g.t_us / 1e6 == pytest.approx(p.gps.latency_s, abs=1.0 / 400 + 1e-9)
    assert len(gps) == math.floor((seconds - 1.0 / 400 - p.gps.latency_s) * p.gps.rate_hz) + 1
    # on the ground at home: the fix is home's, within its noise
    assert all(abs(g.lat_deg - load_vehicle().home.latitude_deg) < 1e-4 and g.fix_type == 3 for _, g in gps)


def test_the_sensors_repeat_with_the_seed_and_change_with_another(fly):
    def imu_values(seed):
        return [decode_hil_sensor(m).accel for _, _, msgs in fly(100, sensors="raw", seed=seed)
                for m in msgs if m.get_type() == "HIL_SENSOR"]
    a, b, c = imu_values(0), imu_values(0), imu_values(1)
    assert a == b and a != c


def test_the_state_link_carries_no_hil_message(fly):
    kinds = {m.get_type() for _, _, msgs in fly(50) for m in msgs}
    assert kinds == {"SYSTEM_TIME", "ATTITUDE", "LOCAL_POSITION_NED", "BATTERY_STATUS"}


def test_a_sensor_fault_reaches_the_wire_at_its_time(fly):
    frames = fly(sensors="raw", sensor_faults="gps_lost@1.0")
    fixes = [decode_hil_gps(m) for _, _, msgs in frames for m in msgs if m.get_type() == "HIL_GPS"]
    assert all((g.fix_type >= 3) == (g.t_us < 1_000_000) for g in fixes)
    assert any(g.fix_type < 3 for g in fixes)


# --- the flight controller's side: the estimator's frames ------------------------------------------------------

def _feed_all(frames, asm):
    out = []
    for t, _, msgs in frames:
        got, others = asm.feed(msgs)
        out.append((t, got, others))
    return out


def test_the_controller_gets_a_frame_per_datagram_at_its_time_from_the_estimator(fly):
    home = load_vehicle().home
    asm = RawFrameAssembler(home)
    out = _feed_all(fly(1200, sensors="raw"), asm)
    assert all(len(got) == 1 and got[0].t_us == round(t * 1e6) for t, got, _ in out)
    assert out[0][1][0].frame == AT_REST                       # before the estimator aligns: at rest at home
    assert {m.get_type() for _, _, others in out for m in others} == {"BATTERY_STATUS"}
    assert asm.readings["imu"] == 1200 and asm.readings["gps"] > 0 and asm.rejected == asm.ignored == 0
    f = out[-1][1][0].frame                                    # at rest on the ground, 3 s in: level, still
    assert abs(f.roll) < 0.02 and abs(f.pitch) < 0.02 and math.hypot(f.vx, f.vy) < 0.1
    assert asm.truth is not None and asm.truth.t_us == round(out[-1][0] * 1e6)


def test_hostile_hil_messages_are_counted_and_the_frame_goes_on(fly):
    asm = RawFrameAssembler(load_vehicle().home)
    codec = Codec(1, 25)
    bad = ImuSample(1000, (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), (0.2, 0.0, 0.4), 1000.0, 100.0, 20.0, ACCEL | GYRO)
    msgs = Codec(9, 1).parse(encode_system_time(codec, 2500) + encode_hil_sensor(codec, bad._replace(t_us=2500))
                             + encode_hil_sensor(codec, bad._replace(accel=(0.0, 0.0, -9.8), gyro=(500.0, 0, 0))))
    frames, _ = asm.feed(msgs)
    assert [f.t_us for f in frames] == [2500] and asm.rejected == 2 and asm.readings["imu"] == 0
    no_time = Codec(9, 1).parse(encode_hil_sensor(codec, bad._replace(accel=(0.0, 0.0, -9.8))))
    assert asm.feed(no_time) == ([], []) and asm.ignored == 1


def test_an_unknown_accuracy_with_a_fix_and_a_reading_from_the_future_are_dropped_not_fatal():
    asm = RawFrameAssembler(load_vehicle().home)
    codec, rx = Codec(1, 25), Codec(9, 1)
    unknown_eph = codec.pack(mavlink.MAVLink_hil_gps_message(2500, 3, -353632610, 1491652300, 584000, 65535, 65535,
                                                            0, 0, 0, 0, 65535, 10, 0, 0))
    frames, _ = asm.feed(rx.parse(encode_system_time(codec, 2500) + unknown_eph))
    assert [f.t_us for f in frames] == [2500] and asm.rejected == 1 and asm.readings["gps"] == 0
    future = ImuSample(2 ** 63, (0.0, 0.0, -9.8), (0.0, 0.0, 0.0), (0.2, 0.0, 0.4), 945.0, 584.0, 15.0, ACCEL | GYRO)
    asm.feed(rx.parse(encode_system_time(codec, 5000) + encode_hil_sensor(codec, future)))
    assert asm.rejected == 2 and asm.readings["imu"] == 0
    asm.feed(rx.parse(encode_system_time(codec, 7500) + encode_hil_sensor(codec, future._replace(t_us=7500))))
    assert asm.readings["imu"] == 1 and asm.estimator.t_us == 7500         # the estimator's clock was not taken
