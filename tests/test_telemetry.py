"""The autopilot's status as MAVLink (hexlink.telemetry) and the pure helpers of the GCS layer (hexlink.gcs).

Frames: the code is NWU (x north, y west, z up) / FLU; MAVLink is NED / FRD. Every builder's message must
pack with a pymavlink MAVLink object, and decoding it back must give the fields tested here.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as m

from firmware_model.autopilot import Autopilot, Landed, Mode, Status
from firmware_model.gains import load_preset
from firmware_model.params import ParamStore, parameter_table
from firmware_model.settings import load_flight_settings
from hexlink import telemetry as tm
from hexlink.gcs import GcsServer, LinkSpec, _masked, _param_name, parse_gcs_url
from hexlink.wire import statustext
from sim.params import Home, load_vehicle

HOME = Home()
DEG_PER_M = math.degrees(1.0 / tm.EARTH_RADIUS_M)


def status(**kw) -> Status:
    base = dict(armed=False, mode=Mode.STABILIZE, landed=Landed.ON_GROUND, frame=(0.0,) * 12, t_s=12.345,
                pwm=(1000,) * 6, sim_link_ok=True, prearm_ok=True, controller="smc", target=(0.0, 0.0, 0.0))
    base.update(kw)
    return Status(**base)


def frame(**kw) -> tuple[float, ...]:
    keys = ("x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw", "p", "q", "r")
    return tuple(float(kw.get(k, 0.0)) for k in keys)


def roundtrip(msg):
    """Pack with one MAVLink endpoint and parse with another: what a ground station receives."""
    buf = msg.pack(m.MAVLink(None, 1, 1))
    got = m.MAVLink(None, 255, 190).parse_buffer(buf)
    assert got and len(got) == 1, got
    assert got[0].get_type() == msg.get_type()
    return got[0]


# --- heartbeat -------------------------------------------------------------------------------------------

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


# --- positions -------------------------------------------------------------------------------------------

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


# --- local <-> global ------------------------------------------------------------------------------------

@settings(derandomize=True, max_examples=300, deadline=None)
@given(x=st.floats(min_value=-5000, max_value=5000, allow_nan=False),
       y=st.floats(min_value=-5000, max_value=5000, allow_nan=False),
       z=st.floats(min_value=-100, max_value=3000, allow_nan=False),
       home=st.sampled_from([HOME, Home(47.397742, 8.545594, 488.0), Home(0.0, 0.0, 0.0),
                             Home(-60.0, -179.9, 10.0)]))
def test_local_global_round_trip_within_a_millimetre(x, y, z, home):
    lat, lon, alt = tm.local_to_global(home, x, y, z)
    assert alt == pytest.approx(home.altitude_amsl_m + z)
    bx, by = tm.global_to_local(home, lat, lon)
    assert math.hypot(bx - x, by - y) < 1e-3


def test_local_to_global_directions():
    lat, lon, _ = tm.local_to_global(HOME, 1000.0, 0.0, 0.0)
    assert lat > HOME.latitude_deg and lon == HOME.longitude_deg
    assert (lat - HOME.latitude_deg) * 111_319.49 == pytest.approx(1000.0, rel=1e-4)
    lat, lon, _ = tm.local_to_global(HOME, 0.0, 1000.0, 0.0)         # west
    assert lat == HOME.latitude_deg and lon < HOME.longitude_deg
    lat, lon, _ = tm.local_to_global(HOME, 0.0, -1000.0, 0.0)        # east
    assert lon > HOME.longitude_deg
    assert tm.global_to_local(HOME, HOME.latitude_deg, HOME.longitude_deg) == (0.0, 0.0)


# --- status ----------------------------------------------------------------------------------------------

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
    assert ss.voltage_battery == tm.BATTERY_MV and ss.battery_remaining == 100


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
    "battery_status": lambda s: tm.battery_status(),
    "system_time": lambda s: tm.system_time(s),
    "servo_output_raw": lambda s: tm.servo_output_raw(s),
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


# --- gcs helpers -----------------------------------------------------------------------------------------

@pytest.mark.parametrize("url, kind, addr", [
    ("udpin:0.0.0.0:14550", "udpin", ("0.0.0.0", 14550)),
    ("udpout:127.0.0.1:14560", "udpout", ("127.0.0.1", 14560)),
    ("tcpin:127.0.0.1:5760", "tcpin", ("127.0.0.1", 5760)),
    ("udp://:14550", "udpin", ("127.0.0.1", 14550)),
    ("udp:0.0.0.0:14551", "udpin", ("0.0.0.0", 14551)),
    ("tcp://0.0.0.0:5761", "tcpin", ("0.0.0.0", 5761)),
    ("udpout://10.0.0.2:14550", "udpout", ("10.0.0.2", 14550)),
    ("127.0.0.1:14550", "udpout", ("127.0.0.1", 14550)),
    ("192.168.1.5:14550", "udpout", ("192.168.1.5", 14550)),
    ("14555", "udpout", ("127.0.0.1", 14555)),
    ("  udpin:14551 ", "udpin", ("127.0.0.1", 14551)),
])
def test_parse_gcs_url(url, kind, addr):
    spec = parse_gcs_url(url)
    assert spec == LinkSpec(kind, addr)
    assert spec.label == f"{kind}:{addr[0]}:{addr[1]}"


@pytest.mark.parametrize("url", ["udpin:", "udpout:host", "tcpin:1.2.3.4:0", "tcpin:1.2.3.4:70000", "foo", "",
                                 "udpin:1.2.3.4:port"])
def test_parse_gcs_url_refuses_bad_addresses(url):
    with pytest.raises(ValueError):
        parse_gcs_url(url)


@pytest.mark.parametrize("url", ["tcpout:127.0.0.1:5760", "udpn:127.0.0.1:14550", "serial:/dev/tty:57600"])
def test_parse_gcs_url_refuses_an_unknown_scheme(url):
    with pytest.raises(ValueError):
        parse_gcs_url(url)


@pytest.mark.parametrize("mask, out", [
    (0, (1.0, 2.0, 3.0)),
    (0b001, (None, 2.0, 3.0)),
    (0b010, (1.0, None, 3.0)),
    (0b100, (1.0, 2.0, None)),
    (0b111, (None, None, None)),
    (0b0000_1111_1111_1000, (1.0, 2.0, 3.0)),      # velocity/acceleration/yaw bits ignore nothing here
    (0xFFFF, (None, None, None)),
])
def test_masked(mask, out):
    assert _masked(mask, 1.0, 2.0, 3.0) == out


@pytest.mark.parametrize("raw, name", [
    (b"SMC_Z_LAMBDA\x00\x00\x00\x00", "SMC_Z_LAMBDA"),
    (b"HX_CTRL\x00junk", "HX_CTRL"),
    (b"ABCDEFGHIJKLMNOP", "ABCDEFGHIJKLMNOP"),       # 16 characters: no terminator
    ("RTL_ALT", "RTL_ALT"),
    ("RTL_ALT\x00\x00", "RTL_ALT"),
    (" LAND_SPEED ", "LAND_SPEED"),
    (b"", ""),
    (b"\xffX", "\ufffdX"),
])
def test_param_name(raw, name):
    assert _param_name(raw) == name


# --- the GCS server's command layer (loopback udpin on port 0: nothing is sent) ---------------------------

class FakeBrain:
    def __init__(self, f=None):
        self.f = f
        self.targets = []
        self.messages = []
        self.changed = False

    def status(self):
        return status(frame=self.f, armed=True, mode=Mode.GUIDED, landed=Landed.IN_AIR)

    def set_position_target(self, x, y, z):
        self.targets.append((x, y, z))

    def drain_messages(self):
        out, self.messages = self.messages, []
        return out


def make_server(brain, params=None):
    pre = load_preset()
    params = params or ParamStore(parameter_table(pre.smc, pre.pid, load_flight_settings(), "smc", 400.0, 1))
    return GcsServer([LinkSpec("udpin", ("127.0.0.1", 0))], brain, params, HOME, 1, (1000, 2000))


@pytest.fixture
def autopilot_server():
    pre = load_preset()
    store = ParamStore(parameter_table(pre.smc, pre.pid, load_flight_settings(), "smc", 400.0, 1))
    ap = Autopilot(load_vehicle(), pre.smc, pre.pid, store, 400.0, wall_clock=lambda: 0.0)
    ap.step(0, (0.0,) * 12)
    server = make_server(ap, store)
    yield server, ap, store
    server.close()


def test_server_commands(autopilot_server):
    server, ap, _ = autopilot_server
    p = (0.0,) * 7
    assert server._execute(m.MAV_CMD_DO_SET_MODE, (1.0, 4.0) + p[2:], None)[0] == m.MAV_RESULT_ACCEPTED
    assert ap.mode == Mode.GUIDED
    assert server._execute(m.MAV_CMD_DO_SET_MODE, (0.0, 5.0) + p[2:], None)[0] == m.MAV_RESULT_UNSUPPORTED
    assert server._execute(m.MAV_CMD_DO_SET_MODE, (1.0, math.nan) + p[2:], None)[0] == m.MAV_RESULT_DENIED
    assert server._execute(m.MAV_CMD_DO_SET_MODE, (1.0, 3.0) + p[2:], None)[0] == m.MAV_RESULT_FAILED
    assert ap.mode == Mode.GUIDED
    assert server._execute(m.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,) + p[1:], None)[0] == m.MAV_RESULT_ACCEPTED
    assert ap.armed
    takeoff = p[:6] + (5.0,)
    assert server._execute(m.MAV_CMD_NAV_TAKEOFF, takeoff, m.MAV_FRAME_GLOBAL)[0] == m.MAV_RESULT_DENIED
    assert ap.landed == Landed.ON_GROUND
    assert server._execute(m.MAV_CMD_NAV_TAKEOFF, takeoff, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)[0] == \
        m.MAV_RESULT_ACCEPTED
    assert ap.landed == Landed.TAKEOFF
    assert server._execute(m.MAV_CMD_COMPONENT_ARM_DISARM, p, None)[0] == m.MAV_RESULT_FAILED
    assert server._execute(m.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, 21196.0) + p[2:], None)[0] == \
        m.MAV_RESULT_ACCEPTED
    assert not ap.armed
    assert server._execute(m.MAV_CMD_COMPONENT_ARM_DISARM, (0.5,) + p[1:], None)[0] == m.MAV_RESULT_DENIED
    assert server._execute(m.MAV_CMD_DO_FLIGHTTERMINATION, p, None)[0] == m.MAV_RESULT_UNSUPPORTED
    assert server.counts["unsupported"] == 1
    result, follow = server._execute(m.MAV_CMD_REQUEST_MESSAGE, (float(m.MAVLINK_MSG_ID_AUTOPILOT_VERSION),) + p[1:],
                                     None)
    assert result == m.MAV_RESULT_ACCEPTED and follow.get_type() == "AUTOPILOT_VERSION"
    assert server._execute(m.MAV_CMD_REQUEST_MESSAGE, (99999.0,) + p[1:], None)[0] == m.MAV_RESULT_DENIED


def test_server_param_set_refusal_keeps_the_value(autopilot_server):
    server, ap, store = autopilot_server
    server._param_set(None, None, m.MAVLink_param_set_message(1, 1, b"LAND_SPEED", 5000.0, 9))
    assert store.get("LAND_SPEED") == 50
    assert server.counts["param_refused"] == 1 and server.counts["param_sets"] == 0
    server._param_set(None, None, m.MAVLink_param_set_message(1, 1, b"LAND_SPEED", 120.0, 9))
    assert store.get("LAND_SPEED") == 120 and ap.settings.land_speed_mps == pytest.approx(1.2)
    assert server.counts["param_sets"] == 1
    server._param_set(None, None, m.MAVLink_param_set_message(1, 1, b"NOPE", 1.0, 9))
    assert server.counts["param_sets"] == 1 and server.counts["param_refused"] == 1


def test_server_local_targets_become_nwu():
    brain = FakeBrain(frame(x=10.0, y=5.0, z=2.0))
    server = make_server(brain)
    try:
        msg = m.MAVLink_set_position_target_local_ned_message(0, 1, 1, m.MAV_FRAME_LOCAL_NED, 0b111111111000,
                                                              1.0, 2.0, -3.0, 0, 0, 0, 0, 0, 0, 0, 0)
        server._target_local(None, None, msg)
        assert brain.targets[-1] == (1.0, -2.0, 3.0)
        msg.coordinate_frame = m.MAV_FRAME_LOCAL_OFFSET_NED
        msg.x, msg.y, msg.z = 1.0, 2.0, -1.0               # 1 m north, 2 m east, 1 m up of where it is
        server._target_local(None, None, msg)
        assert brain.targets[-1] == pytest.approx((11.0, 3.0, 3.0))
        msg.coordinate_frame = m.MAV_FRAME_LOCAL_NED
        msg.type_mask = 0b111111111100                      # z ignored
        server._target_local(None, None, msg)
        assert brain.targets[-1] == (1.0, -2.0, None)
        msg.type_mask = 0b111111111111
        server._target_local(None, None, msg)
        assert len(brain.targets) == 3
        assert brain.messages[-1][0] == 4
        msg.type_mask = 0
        msg.coordinate_frame = m.MAV_FRAME_BODY_NED
        server._target_local(None, None, msg)
        assert len(brain.targets) == 3
    finally:
        server.close()


def test_server_global_targets_become_local():
    brain = FakeBrain(frame())
    server = make_server(brain)
    try:
        lat, lon, _ = tm.local_to_global(HOME, 30.0, -40.0, 0.0)
        msg = m.MAVLink_set_position_target_global_int_message(0, 1, 1, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                               0b111111111000, round(lat * 1e7), round(lon * 1e7),
                                                               12.0, 0, 0, 0, 0, 0, 0, 0, 0)
        server._target_global(None, None, msg)
        x, y, z = brain.targets[-1]
        assert (x, y) == pytest.approx((30.0, -40.0), abs=0.02) and z == 12.0
        msg.coordinate_frame = m.MAV_FRAME_GLOBAL_INT
        msg.alt = HOME.altitude_amsl_m + 7.0
        server._target_global(None, None, msg)
        assert brain.targets[-1][2] == pytest.approx(7.0)
    finally:
        server.close()
