"""The raw-sensor link's messages: encoded as pymavlink encodes them, decoded to the same values, and hostile values
dropped."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink.link.raw_sensors import (
    ACCEL,
    BARO,
    GYRO,
    MAG,
    GpsSample,
    ImuSample,
    TruthSample,
    decode_hil_gps,
    decode_hil_sensor,
    decode_hil_state_quaternion,
    encode_hil_gps,
    encode_hil_sensor,
    encode_hil_state_quaternion,
)
from hexlink.link.wire import SIM_COMPONENT_ID, Codec

IMU = ImuSample(1_234_567, (0.1, -0.2, -9.81), (0.01, 0.02, -0.03), (0.21, 0.01, 0.42), 1013.25, 12.5, 25.0,
                ACCEL | GYRO | MAG | BARO, 0)
GPS = GpsSample(2_000_000, -0.1807, -78.4678, 2850.25, (1.5, -2.0, 0.3), 0.8, 1.2, 3, 12, 0)
TRUTH = TruthSample(3_000_000, (0.9998, 0.01, -0.015, 0.005), (0.1, -0.2, 0.3), -0.1807, -78.4678, 2850.0,
                    (1.0, 2.0, -0.5), (0.0, 0.0, -9.80665))


def _one(data: bytes):
    rx = Codec(9, 1)
    msgs = rx.parse(data)
    assert len(msgs) == 1 and rx.rejected == 0
    return msgs[0]


def _normalise(q):
    n = math.sqrt(sum(c * c for c in q))
    return tuple(c / n for c in q)


def test_hil_sensor_goes_through_the_precompiled_codec_and_comes_back():
    codec = Codec(1, SIM_COMPONENT_ID)
    data = encode_hil_sensor(codec, IMU)
    ref = mavlink.MAVLink(None, srcSystem=1, srcComponent=SIM_COMPONENT_ID)
    expect = mavlink.MAVLink_hil_sensor_message(IMU.t_us, *IMU.accel, *IMU.gyro, *IMU.mag, IMU.pressure_hpa, 0.0,
                                                 IMU.pressure_alt_m, IMU.temperature_c, IMU.updated, 0).pack(ref)
    assert data == expect                                 # byte for byte what pymavlink packs
    back = decode_hil_sensor(_one(data))
    assert back.t_us == IMU.t_us and back.updated == IMU.updated
    for got, want in zip(back.accel + back.gyro + back.mag, IMU.accel + IMU.gyro + IMU.mag):
        assert got == pytest.approx(want, rel=1e-6)       # float32 on the wire
    assert back.pressure_hpa == pytest.approx(1013.25) and back.pressure_alt_m == pytest.approx(12.5)


def test_hil_gps_keeps_its_units():
    back = decode_hil_gps(_one(encode_hil_gps(Codec(1, SIM_COMPONENT_ID), GPS)))
    assert back.lat_deg == pytest.approx(GPS.lat_deg, abs=1e-7) and back.lon_deg == pytest.approx(GPS.lon_deg, abs=1e-7)
    assert back.alt_m == pytest.approx(GPS.alt_m, abs=1e-3)
    assert back.vel_ned == pytest.approx(GPS.vel_ned, abs=0.01)
    assert (back.eph_m, back.epv_m, back.fix_type, back.satellites) == (0.8, 1.2, 3, 12)
    msg = _one(encode_hil_gps(Codec(1, SIM_COMPONENT_ID), GPS))
    assert msg.vel == 250 and msg.cog == round(math.degrees(math.atan2(-2.0, 1.5)) * 100) % 36000


def test_hil_state_quaternion_is_the_truth_in_its_units():
    truth = TRUTH._replace(quat=_normalise(TRUTH.quat))
    back = decode_hil_state_quaternion(_one(encode_hil_state_quaternion(Codec(1, SIM_COMPONENT_ID), truth)))
    assert back.quat == pytest.approx(truth.quat, rel=1e-6) and back.rates == pytest.approx(truth.rates, rel=1e-6)
    assert back.vel_ned == pytest.approx(truth.vel_ned, abs=0.01)
    assert back.accel == pytest.approx(truth.accel, abs=0.01)          # mG on the wire
    assert back.alt_m == pytest.approx(2850.0)


@pytest.mark.parametrize("change", [
    {"accel": (math.nan, 0.0, 0.0)}, {"gyro": (0.0, math.inf, 0.0)}, {"accel": (5000.0, 0.0, 0.0)},
    {"gyro": (0.0, 0.0, 200.0)}, {"mag": (50.0, 0.0, 0.0)}, {"pressure_hpa": -1.0}, {"pressure_hpa": 5000.0},
    {"temperature_c": 900.0}, {"pressure_alt_m": 1e7},
])
def test_a_hil_sensor_that_no_sensor_reads_is_dropped(change):
    assert decode_hil_sensor(_one(encode_hil_sensor(Codec(1, SIM_COMPONENT_ID), IMU._replace(**change)))) is None


def test_a_field_not_updated_is_not_judged():
    stale = IMU._replace(mag=(50.0, 0.0, 0.0), updated=ACCEL | GYRO)
    assert decode_hil_sensor(_one(encode_hil_sensor(Codec(1, SIM_COMPONENT_ID), stale))) is not None


def test_a_fix_off_the_earth_and_a_broken_truth_are_dropped():
    codec = Codec(1, SIM_COMPONENT_ID)
    bad_lat = mavlink.MAVLink_hil_gps_message(0, 3, 950_000_000, 0, 0, 80, 120, 0, 0, 0, 0, 0, 10, 0, 0)
    assert decode_hil_gps(_one(codec.pack(bad_lat))) is None
    assert decode_hil_gps(_one(encode_hil_gps(codec, GPS._replace(fix_type=3)))) is not None
    assert decode_hil_gps(_one(codec.pack(mavlink.MAVLink_hil_gps_message(0, 9, 0, 0, 0, 80, 120, 0, 0, 0, 0, 0,
                                                                          10, 0, 0)))) is None
    unknown = decode_hil_gps(_one(codec.pack(mavlink.MAVLink_hil_gps_message(0, 1, 0, 0, 0, 65535, 65535, 65535,
                                                                             0, 0, 0, 65535, 255, 0, 0))))
    assert unknown.eph_m == math.inf and unknown.epv_m == math.inf
    assert decode_hil_state_quaternion(_one(encode_hil_state_quaternion(codec, TRUTH._replace(quat=(2, 0, 0, 0)))))\
        is None
    assert decode_hil_state_quaternion(_one(encode_hil_state_quaternion(
        codec, TRUTH._replace(quat=(math.nan, 0, 0, 0))))) is None
