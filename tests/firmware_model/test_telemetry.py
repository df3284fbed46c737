"""The autopilot's status as MAVLink (firmware_model.gcs.telemetry).

Frames: the code is NWU (x north, y west, z up) / FLU; MAVLink is NED / FRD."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as m

from firmware_model.autopilot import Landed, Mode, Status
from firmware_model.control.gains import load_preset
from firmware_model.gcs import telemetry as tm
from firmware_model.geodesy import EARTH_RADIUS_M, global_to_local, local_to_global
from firmware_model.interface import RC_LOST, RC_NONE, RC_OK, BatteryState
from firmware_model.params import ParamStore, parameter_table
from firmware_model.settings import load_flight_settings
from hexlink.link.airframe import Home
from hexlink.link.state import ZERO_FRAME, SensorFrame
from hexlink.link.wire import statustext

HOME = Home()


DEG_PER_M = math.degrees(1.0 / EARTH_RADIUS_M)


def status(**kw) -> Status:
    base = dict(armed=False, mode=Mode.STABILIZE, landed=Landed.ON_GROUND, frame=ZERO_FRAME, t_s=12.345,
                pwm=(1000,) * 6, sim_link_ok=True, prearm_ok=True, controller="smc", target=(0.0, 0.0, 0.0))
    base.update(kw)
    return Status(**base)


def frame(**kw) -> SensorFrame:
    return SensorFrame(**{k: float(kw.get(k, 0.0)) for k in SensorFrame._fields})


def roundtrip(msg):
    """Pack with one MAVLink endpoint and parse with another: what a ground station receives."""
    buf = msg.pack(m.MAVLink(None, 1, 1))
    got = m.MAVLink(None, 255, 190).parse_buffer(buf)
    assert got and len(got) == 1, got
    assert got[0].get_type() == msg.get_type()
    return got[0]


@pytest.mark.parametrize("mode", list(Mode))
@pytest.mark.parametrize("armed", [False, True])
def test_heartbeat_fields(mode, armed):
    hb = roundtrip(tm.heartbeat(status(mode=mode, armed=armed)))
    assert hb.type == 13 == m.MAV_TYPE_HEXAROTOR
    assert hb.autopilot == 3 == m.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert bool(hb.base_mode & 128) is armed
    assert bool(hb.base_mode & m.MAV_MODE_FLAG_GUIDED_ENABLED) is (mode == Mode.GUIDED)
    assert hb.custom_mode == int(mode)
    assert hb.system_status == (m.MAV_STATE_ACTIVE if armed else m.MAV_STATE_STANDBY)
    assert hb.mavlink_version == 3


def test_heartbeat_critical_only_when_armed_without_the_simulator():
    assert tm.heartbeat(status(armed=True, sim_link_ok=False)).system_status == m.MAV_STATE_CRITICAL
    assert tm.heartbeat(status(armed=False, sim_link_ok=False)).system_status == m.MAV_STATE_STANDBY


def test_global_position_int_at_home():
    gp = roundtrip(tm.global_position_int(status(), HOME))
    assert gp.lat == round(HOME.latitude_deg * 1e7)
    assert gp.lon == round(HOME.longitude_deg * 1e7)
    assert gp.alt == round(HOME.altitude_amsl_m * 1000)
    assert gp.relative_alt == 0
    assert gp.time_boot_ms == 12345


def test_global_position_int_relative_alt_mm_and_lat_lon_around_home():
    gp = roundtrip(tm.global_position_int(status(frame=frame(x=100.0, y=50.0, z=5.25)), HOME))
    assert gp.relative_alt == 5250
    assert gp.alt == round((HOME.altitude_amsl_m + 5.25) * 1000)
    # 100 m north: latitude up; 50 m west: longitude down
    assert gp.lat - round(HOME.latitude_deg * 1e7) == pytest.approx(100.0 * DEG_PER_M * 1e7, abs=1)
    dlon = -50.0 * DEG_PER_M / math.cos(math.radians(HOME.latitude_deg)) * 1e7
    assert gp.lon - round(HOME.longitude_deg * 1e7) == pytest.approx(dlon, abs=1)
    assert gp.lon < round(HOME.longitude_deg * 1e7)


def test_global_position_int_velocities_are_ned_cm_per_s():
    gp = roundtrip(tm.global_position_int(status(frame=frame(vx=1.0, vy=2.0, vz=3.0)), HOME))
    assert (gp.vx, gp.vy, gp.vz) == (100, -200, -300)       # north, east, down (climbing: vz < 0)
    gp = roundtrip(tm.global_position_int(status(frame=frame(vz=-0.5)), HOME))
    assert gp.vz == 50                                      # descending: positive down


def test_global_position_int_velocities_saturate_at_int16():
    gp = roundtrip(tm.global_position_int(status(frame=frame(vx=1000.0, vy=1000.0)), HOME))
    assert gp.vx == 32767 and gp.vy == -32768


@pytest.mark.parametrize("yaw_nwu_deg, hdg", [(0, 0), (90, 27000), (-90, 9000), (180, 18000), (-180, 18000),
                                              (45, 31500), (-0.004, 0), (0.004, 0), (359.996, 0)])
def test_heading_in_centidegrees_clockwise_from_north(yaw_nwu_deg, hdg):
    gp = tm.global_position_int(status(frame=frame(yaw=math.radians(yaw_nwu_deg))), HOME)
    assert gp.hdg == hdg


@settings(derandomize=True, max_examples=200, deadline=None)
@given(st.floats(min_value=-20.0, max_value=20.0, allow_nan=False))
def test_heading_always_in_0_35999(yaw):
    gp = tm.global_position_int(status(frame=frame(yaw=yaw)), HOME)
    assert 0 <= gp.hdg <= 35999
    hud = tm.vfr_hud(status(frame=frame(yaw=yaw)), HOME, 1000, 2000)
    assert 0 <= hud.heading <= 359
    assert hud.heading == gp.hdg // 100


def test_local_position_ned_signs():
    f = frame(x=1.0, y=2.0, z=3.0, vx=0.1, vy=0.2, vz=0.3)
    lp = roundtrip(tm.local_position_ned(status(frame=f)))
    assert (lp.x, lp.y, lp.z) == pytest.approx((1.0, -2.0, -3.0))
    assert (lp.vx, lp.vy, lp.vz) == pytest.approx((0.1, -0.2, -0.3))


def test_attitude_ned_frd_signs():
    f = frame(roll=0.1, pitch=0.2, yaw=0.3, p=0.01, q=0.02, r=0.03)
    att = roundtrip(tm.attitude(status(frame=f)))
    assert (att.roll, att.pitch, att.yaw) == pytest.approx((0.1, -0.2, -0.3))
    assert (att.rollspeed, att.pitchspeed, att.yawspeed) == pytest.approx((0.01, -0.02, -0.03))


def test_gps_raw_int():
    g = roundtrip(tm.gps_raw_int(status(frame=frame(z=2.0, vy=-3.0)), HOME))     # 3 m/s east
    assert g.fix_type == 3
    assert g.cog == 9000
    assert g.vel == 300
    assert g.alt == round((HOME.altitude_amsl_m + 2.0) * 1000)
    assert g.time_usec == 12345000
    slow = tm.gps_raw_int(status(frame=frame(vx=0.1)), HOME)
    assert slow.cog == 65535                                   # course unknown when (nearly) still
    assert tm.gps_raw_int(status(sim_link_ok=False), HOME).fix_type == 0


def test_vfr_hud():
    hud = roundtrip(tm.vfr_hud(status(frame=frame(z=4.0, vx=3.0, vy=4.0, vz=1.5), pwm=(1500,) * 6), HOME, 1000, 2000))
    assert hud.groundspeed == pytest.approx(5.0)
    assert hud.climb == pytest.approx(1.5)                     # climb positive up
    assert hud.alt == pytest.approx(HOME.altitude_amsl_m + 4.0)
    assert hud.throttle == 50
    assert tm.vfr_hud(status(pwm=(1000,) * 6), HOME, 1000, 2000).throttle == 0
    assert tm.vfr_hud(status(pwm=(2000,) * 6), HOME, 1000, 2000).throttle == 100
    assert tm.vfr_hud(status(pwm=(2200,) * 6), HOME, 1000, 2000).throttle == 100
    assert tm.vfr_hud(status(pwm=()), HOME, 1000, 2000).throttle == 0


@settings(derandomize=True, max_examples=300, deadline=None)
@given(x=st.floats(min_value=-5000, max_value=5000, allow_nan=False),
       y=st.floats(min_value=-5000, max_value=5000, allow_nan=False),
       z=st.floats(min_value=-100, max_value=3000, allow_nan=False),
       home=st.sampled_from([HOME, Home(47.397742, 8.545594, 488.0), Home(0.0, 0.0, 0.0),
                             Home(-60.0, -179.9, 10.0)]))
def test_local_global_round_trip_within_a_millimetre(x, y, z, home):
    lat, lon, alt = local_to_global(home, x, y, z)
    assert alt == pytest.approx(home.altitude_amsl_m + z)
    bx, by = global_to_local(home, lat, lon)
    assert math.hypot(bx - x, by - y) < 1e-3


def test_local_to_global_directions():
    lat, lon, _ = local_to_global(HOME, 1000.0, 0.0, 0.0)
    assert lat > HOME.latitude_deg and lon == HOME.longitude_deg
    assert (lat - HOME.latitude_deg) * 111_319.49 == pytest.approx(1000.0, rel=1e-4)
    lat, lon, _ = local_to_global(HOME, 0.0, 1000.0, 0.0)         # west
    assert lat == HOME.latitude_deg and lon < HOME.longitude_deg
    lat, lon, _ = local_to_global(HOME, 0.0, -1000.0, 0.0)        # east
    assert lon > HOME.longitude_deg
    assert global_to_local(HOME, HOME.latitude_deg, HOME.longitude_deg) == (0.0, 0.0)


@pytest.mark.parametrize("armed", [False, True])
@pytest.mark.parametrize("prearm_ok", [False, True])
@pytest.mark.parametrize("link", [False, True])
def test_sys_status_health(armed, prearm_ok, link):
    ss = roundtrip(tm.sys_status(status(armed=armed, prearm_ok=prearm_ok, sim_link_ok=link), 0.0, 0))
    for field in (ss.onboard_control_sensors_present, ss.onboard_control_sensors_enabled):
        assert field & m.MAV_SYS_STATUS_GEOFENCE and field & m.MAV_SYS_STATUS_PREARM_CHECK
        assert field & tm.SENSORS == tm.SENSORS
    health = ss.onboard_control_sensors_health
    assert health & m.MAV_SYS_STATUS_GEOFENCE                           # always
    assert bool(health & m.MAV_SYS_STATUS_PREARM_CHECK) is (prearm_ok or armed)
    assert bool(health & m.MAV_SYS_STATUS_SENSOR_3D_GYRO) is link
    assert bool(health & m.MAV_SYS_STATUS_SENSOR_GPS) is link
    assert ss.voltage_battery == 65535 and ss.current_battery == -1 and ss.battery_remaining == -1   # unknown
    assert not ss.onboard_control_sensors_present & m.MAV_SYS_STATUS_SENSOR_BATTERY


PACK = BatteryState(15.42, 13.2, 1234.4, 75, 0, True)


def test_a_known_pack_is_in_sys_status_and_battery_status():
    ss = roundtrip(tm.sys_status(status(battery=PACK), 0.0, 0))
    assert (ss.voltage_battery, ss.current_battery, ss.battery_remaining) == (15420, 1320, 75)
    assert ss.onboard_control_sensors_present & ss.onboard_control_sensors_health & m.MAV_SYS_STATUS_SENSOR_BATTERY
    bs = roundtrip(tm.battery_status(status(battery=PACK)))
    assert bs.voltages == [15420] + [65535] * 9 and bs.current_battery == 1320 and bs.current_consumed == 1234
    assert bs.battery_remaining == 75 and bs.charge_state == m.MAV_BATTERY_CHARGE_STATE_OK
    low = PACK._replace(failsafe=1, healthy=False, current_a=None, remaining_pct=None)
    ss = roundtrip(tm.sys_status(status(battery=low), 0.0, 0))
    assert not ss.onboard_control_sensors_health & m.MAV_SYS_STATUS_SENSOR_BATTERY        # ArduPilot: failsafed
    assert (ss.current_battery, ss.battery_remaining) == (-1, -1)
    assert roundtrip(tm.battery_status(status(battery=low))).charge_state == m.MAV_BATTERY_CHARGE_STATE_LOW
    assert tm.battery_status(status()) is None                                 # unknown pack: not sent at all


def test_sys_status_link_counters():
    ss = tm.sys_status(status(), 0.0123, 17)
    assert ss.drop_rate_comm == 123 and ss.errors_comm == 17
    ss = roundtrip(tm.sys_status(status(), 2.0, 10 ** 6))
    assert ss.drop_rate_comm == 10000 and ss.errors_comm == 65535


@pytest.mark.parametrize("landed", list(Landed))
def test_extended_sys_state(landed):
    es = roundtrip(tm.extended_sys_state(status(landed=landed, armed=True)))
    assert es.landed_state == int(landed)
    assert es.vtol_state == m.MAV_VTOL_STATE_UNDEFINED
    assert tm.extended_sys_state(status(landed=Landed.UNDEFINED)).landed_state == int(Landed.ON_GROUND)


def test_autopilot_version_has_mavlink2():
    av = roundtrip(tm.autopilot_version(7))
    assert av.capabilities & m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert av.capabilities & m.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    assert av.flight_sw_version == tm.FLIGHT_SW_VERSION
    assert av.uid & 0xFF == 7
    assert bytes(av.flight_custom_version) == b"hexlink\0"


def test_home_position():
    hp = roundtrip(tm.home_position(HOME))
    assert hp.latitude == round(HOME.latitude_deg * 1e7)
    assert hp.longitude == round(HOME.longitude_deg * 1e7)
    assert hp.altitude == round(HOME.altitude_amsl_m * 1000)
    assert list(hp.q) == [1.0, 0.0, 0.0, 0.0]


def test_servo_output_raw_pads_to_eight():
    so = roundtrip(tm.servo_output_raw(status(pwm=(1100, 1200, 1300, 1400, 1500, 1600))))
    assert [so.servo1_raw, so.servo2_raw, so.servo3_raw, so.servo4_raw, so.servo5_raw, so.servo6_raw,
            so.servo7_raw, so.servo8_raw] == [1100, 1200, 1300, 1400, 1500, 1600, 0, 0]
    assert so.time_usec == 12345000


def test_time_fields_wrap_at_32_bits():
    t = 2 ** 32 / 1000 + 1.0                     # past the 32-bit millisecond wrap
    assert tm.attitude(status(t_s=t)).time_boot_ms == int(t * 1000) & 0xFFFFFFFF
    roundtrip(tm.attitude(status(t_s=t)))
    roundtrip(tm.servo_output_raw(status(t_s=t)))
    assert tm.system_time(status(t_s=3.0)).time_boot_ms == 3000


@pytest.mark.parametrize("t_s, ms", [(8.9775, 8977), (8.9785, 8978), (2.03, 2030), (0.0025, 2), (12.345, 12345)])
def test_time_boot_ms_counts_whole_milliseconds_never_ahead_of_the_simulator(t_s, ms):
    """A ground station's clock read from the telemetry is never ahead of the simulator's (a 400 Hz tick ends on
    half a millisecond every other time); a tick on a whole millisecond is that millisecond."""
    assert tm.attitude(status(t_s=t_s)).time_boot_ms == ms
    assert tm.global_position_int(status(t_s=t_s), HOME).time_boot_ms == ms


def test_a_time_that_is_not_a_number_still_packs():
    assert tm.attitude(status(t_s=math.nan)).time_boot_ms == 0
    roundtrip(tm.attitude(status(t_s=math.inf)))


@pytest.mark.parametrize("text, sent", [
    ("PreArm: no sensor frames from the simulator", "PreArm: no sensor frames from the simulator"),
    ("x" * 80, "x" * 50),
    ("y" * 50, "y" * 50),
    ("caf\u00e9", "caf?"),
    ("", ""),
])
def test_statustext_truncated_to_50_bytes(text, sent):
    msg = statustext(4, text)
    assert len(msg.pack(m.MAVLink(None, 1, 1))) <= 12 + 54 + 2     # MAVLink 2 header + payload + CRC
    got = roundtrip(msg)
    assert got.severity == 4
    assert got.text == sent
    assert len(got.text.encode()) <= 50


def test_param_value_types():
    store = ParamStore(parameter_table(load_preset().smc, load_preset().pid, load_flight_settings(), "smc", 400.0, 1))
    for name in store.names:
        d = store.defs[name]
        pv = roundtrip(tm.param_value(name, store.get(name), d.integer, len(store), store.index(name)))
        assert pv.param_id == name
        assert pv.param_type == (m.MAV_PARAM_TYPE_INT32 if d.integer else m.MAV_PARAM_TYPE_REAL32)
        assert pv.param_value == pytest.approx(store.get(name), rel=1e-6)
        assert pv.param_count == len(store) and pv.param_index == store.index(name)
    assert tm.param_value("HX_CTRL", 1, True, 10, 3).param_type == m.MAV_PARAM_TYPE_INT32
    assert tm.param_value("RTL_ALT", 1500, False, 10, 4).param_type == m.MAV_PARAM_TYPE_REAL32


BUILDERS = {
    "heartbeat": lambda s: tm.heartbeat(s),
    "sys_status": lambda s: tm.sys_status(s, 0.5, 3),
    "attitude": lambda s: tm.attitude(s),
    "local_position_ned": lambda s: tm.local_position_ned(s),
    "global_position_int": lambda s: tm.global_position_int(s, HOME),
    "gps_raw_int": lambda s: tm.gps_raw_int(s, HOME),
    "vfr_hud": lambda s: tm.vfr_hud(s, HOME, 1000, 2000),
    "extended_sys_state": lambda s: tm.extended_sys_state(s),
    "home_position": lambda s: tm.home_position(HOME),
    "battery_status": lambda s: tm.battery_status(s._replace(battery=PACK._replace(voltage_v=1e9, current_a=-1e9,
                                                                                consumed_mah=1e30))),
    "system_time": lambda s: tm.system_time(s),
    "servo_output_raw": lambda s: tm.servo_output_raw(s),
    "rc_channels": lambda s: tm.rc_channels(s),
    "autopilot_version": lambda s: tm.autopilot_version(255),
    "statustext": lambda s: statustext(6, "Arming motors"),
    "param_value": lambda s: tm.param_value("SMC_Z_LAMBDA", 1.5, False, 51, 8),
}


STATUSES = {
    "no_frame": status(frame=None, sim_link_ok=False, prearm_ok=False, pwm=()),
    "flying": status(armed=True, mode=Mode.GUIDED, landed=Landed.IN_AIR, t_s=3600.25, pwm=(1550,) * 6,
                     frame=frame(x=-1234.5, y=987.6, z=55.5, vx=-7.0, vy=3.0, vz=-2.0, roll=0.2, pitch=-0.3,
                                 yaw=-3.1, p=1.0, q=-2.0, r=0.5)),
    "extreme": status(armed=True, mode=Mode.RTL, landed=Landed.LANDING, t_s=10 ** 7,
                      frame=frame(x=5e4, y=-5e4, z=2000.0, vx=400.0, vy=-400.0, vz=400.0, yaw=math.pi)),
}


@pytest.mark.parametrize("st_name", list(STATUSES))
@pytest.mark.parametrize("builder", list(BUILDERS))
def test_every_builder_packs(builder, st_name):
    msg = BUILDERS[builder](STATUSES[st_name])
    mav = m.MAVLink(None, 1, 1)
    buf = msg.pack(mav)
    assert isinstance(buf, (bytes, bytearray)) and len(buf) > 10
    roundtrip(msg)


def _within(lim):
    return st.floats(-lim, lim, allow_nan=False)


believable_frames = st.builds(SensorFrame, *([_within(1e6)] * 3 + [_within(1e4)] * 3 + [_within(4.0)] * 3
                                             + [_within(1e4)] * 3))
homes = st.builds(Home, st.floats(-90, 90), st.floats(-180, 180), st.floats(-1e6, 1e7))


@settings(max_examples=300, deadline=None)
@given(f=believable_frames, t_s=st.floats(0, 2.0 ** 40), home=homes,
       pwm=st.lists(st.integers(0, 65535), min_size=6, max_size=6), armed=st.booleans(),
       drop=st.floats(0, 1), errors=st.integers(0, 10 ** 9))
def test_no_believable_frame_and_no_home_makes_a_message_fail_to_pack(f, t_s, home, pwm, armed, drop, errors):
    """The frames the controller accepts (``hexlink.link.wire.FRAME_LIMITS``) and any home give messages that
    pack: the integer fields are clamped to their widths (this is the crash of a hostile sim-link frame)."""
    s = status(frame=f, t_s=t_s, pwm=tuple(pwm), armed=armed, mode=Mode.GUIDED)
    mav = m.MAVLink(None, 1, 1)
    for build in (tm.heartbeat, tm.attitude, tm.local_position_ned, tm.extended_sys_state, tm.system_time,
                  tm.servo_output_raw, lambda s: tm.sys_status(s, drop, errors),
                  lambda s: tm.vfr_hud(s, home, 1000, 2000), lambda s: tm.global_position_int(s, home),
                  lambda s: tm.gps_raw_int(s, home), lambda s: tm.home_position(home)):
        assert len(build(s).pack(mav)) > 10


def test_sys_status_rc_receiver_bit_and_rc_channels():
    bit = m.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    none, ok, lost = (roundtrip(tm.sys_status(status(rc=rc), 0.0, 0)) for rc in (RC_NONE, RC_OK, RC_LOST))
    assert not none.onboard_control_sensors_present & bit
    assert ok.onboard_control_sensors_present & ok.onboard_control_sensors_enabled & bit
    assert ok.onboard_control_sensors_health & bit
    assert lost.onboard_control_sensors_present & bit and not lost.onboard_control_sensors_health & bit
    rc = roundtrip(tm.rc_channels(status(rc=RC_OK, rc_pwm=(1500, 1400, 1100, 1600))))
    assert rc.chancount == 4 and (rc.chan1_raw, rc.chan2_raw, rc.chan3_raw, rc.chan4_raw) == (1500, 1400, 1100, 1600)
    assert rc.chan5_raw == 65535 and rc.chan18_raw == 65535 and rc.rssi == 255
    assert roundtrip(tm.rc_channels(status())).chancount == 0
