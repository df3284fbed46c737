"""The ground-station side's pure parts: link URLs (firmware_model.gcs.links) and the server's commands,
parameters and targets against a fake flight (firmware_model.gcs.server)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as m

from firmware_model.airframe import load_fc_airframe
from firmware_model.autopilot import Autopilot, Landed, Mode, Status
from firmware_model.control.gains import load_preset
from firmware_model.gcs.links import LinkSpec, parse_gcs_url
from firmware_model.gcs.server import GcsServer, _masked, _param_name
from firmware_model.geodesy import local_to_global
from firmware_model.interface import ACCEPTED
from firmware_model.params import ParamStore, parameter_table
from firmware_model.settings import load_flight_settings
from hexlink.link.airframe import Home
from hexlink.link.state import ZERO_FRAME, SensorFrame

HOME = Home()


def status(**kw) -> Status:
    base = dict(armed=False, mode=Mode.STABILIZE, landed=Landed.ON_GROUND, frame=ZERO_FRAME, t_s=12.345,
                pwm=(1000,) * 6, sim_link_ok=True, prearm_ok=True, controller="smc", target=(0.0, 0.0, 0.0))
    base.update(kw)
    return Status(**base)


def frame(**kw) -> SensorFrame:
    return SensorFrame(**{k: float(kw.get(k, 0.0)) for k in SensorFrame._fields})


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


class FakeFlight:
    """Just what the target handlers use of ``firmware_model.interface.FlightSoftware``."""

    def __init__(self, f=None):
        self.f = f
        self.targets = []
        self.messages = []
        self.changed = False

    def status(self):
        return status(frame=self.f, armed=True, mode=Mode.GUIDED, landed=Landed.IN_AIR)

    def set_position_target(self, x, y, z):
        self.targets.append((x, y, z))
        return ACCEPTED

    def notify(self, severity, text):
        self.messages.append((severity, text))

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
    ap = Autopilot(load_fc_airframe(), pre.smc, pre.pid, store, 400.0, wall_clock=lambda: 0.0)
    ap.step(0, ZERO_FRAME)
    server = make_server(ap, store)
    yield server, ap, store
    server.close()


def test_server_commands(autopilot_server):
    server, ap, _ = autopilot_server
    p = (0.0,) * 7
    assert server.decide(m.MAV_CMD_DO_SET_MODE, (1.0, 4.0) + p[2:], None)[0] == m.MAV_RESULT_ACCEPTED
    assert ap.mode == Mode.GUIDED
    assert server.decide(m.MAV_CMD_DO_SET_MODE, (0.0, 5.0) + p[2:], None)[0] == m.MAV_RESULT_UNSUPPORTED
    assert server.decide(m.MAV_CMD_DO_SET_MODE, (1.0, math.nan) + p[2:], None)[0] == m.MAV_RESULT_DENIED
    assert server.decide(m.MAV_CMD_DO_SET_MODE, (1.0, 3.0) + p[2:], None)[0] == m.MAV_RESULT_FAILED
    assert ap.mode == Mode.GUIDED
    assert server.decide(m.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,) + p[1:], None)[0] == m.MAV_RESULT_ACCEPTED
    assert ap.armed
    takeoff = p[:6] + (5.0,)
    assert server.decide(m.MAV_CMD_NAV_TAKEOFF, takeoff, m.MAV_FRAME_GLOBAL)[0] == m.MAV_RESULT_DENIED
    assert ap.landed == Landed.ON_GROUND
    assert server.decide(m.MAV_CMD_NAV_TAKEOFF, takeoff, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)[0] == \
        m.MAV_RESULT_ACCEPTED
    assert ap.landed == Landed.TAKEOFF
    assert server.decide(m.MAV_CMD_COMPONENT_ARM_DISARM, p, None)[0] == m.MAV_RESULT_FAILED
    assert server.decide(m.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, 21196.0) + p[2:], None)[0] == \
        m.MAV_RESULT_ACCEPTED
    assert not ap.armed
    assert server.decide(m.MAV_CMD_COMPONENT_ARM_DISARM, (0.5,) + p[1:], None)[0] == m.MAV_RESULT_DENIED
    assert server.decide(m.MAV_CMD_DO_FLIGHTTERMINATION, p, None)[0] == m.MAV_RESULT_UNSUPPORTED
    assert server.counts["unsupported"] == 1
    result, follow = server.decide(m.MAV_CMD_REQUEST_MESSAGE, (float(m.MAVLINK_MSG_ID_AUTOPILOT_VERSION),) + p[1:],
                                     None)
    assert result == m.MAV_RESULT_ACCEPTED and follow.get_type() == "AUTOPILOT_VERSION"
    assert server.decide(m.MAV_CMD_REQUEST_MESSAGE, (99999.0,) + p[1:], None)[0] == m.MAV_RESULT_DENIED
    assert server.decide(m.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, math.nan) + p[2:], None)[0] == m.MAV_RESULT_DENIED
    assert server.decide(m.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, math.inf) + p[2:], None)[0] == m.MAV_RESULT_DENIED
    assert not ap.armed                                  # a NaN or infinite force code changes nothing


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
    brain = FakeFlight(frame(x=10.0, y=5.0, z=2.0))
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
    brain = FakeFlight(frame())
    server = make_server(brain)
    try:
        lat, lon, _ = local_to_global(HOME, 30.0, -40.0, 0.0)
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


class Peer:
    next_refusal_text = 0.0


def test_server_pilot_input_rules(autopilot_server):
    """RC_CHANNELS_OVERRIDE and MANUAL_CONTROL against the rules of firmware_model.gcs.commands: values outside
    the ranges are dropped and counted, with one STATUSTEXT a second to the sender; good ones reach the sticks."""
    server, ap, _ = autopilot_server
    sent = []
    server._send = lambda link, peer, msg: sent.append(msg)
    peer = Peer()

    def override(*chans):
        return m.MAVLink_rc_channels_override_message(1, 1, *chans, *([0] * (18 - len(chans))))

    for chans in [(1500, 1500, 2300, 1500), (1500, 799, 1500, 1500), (1, 1500, 1500, 1500)]:
        server._rc_override(None, peer, override(*chans))
    assert server.counts["rc_refused"] == 3 and server.counts["rc_inputs"] == 0 and ap.sticks is None
    assert len(sent) == 1 and sent[0].text == "RC override: chan3 2300 not 800..2200"     # once a second
    server._rc_override(None, peer, override(0, 65535, 1200, 0))
    assert server.counts["rc_inputs"] == 1 and ap.sticks.pwm == (1500, 1500, 1200, 1500)
    peer.next_refusal_text = 0.0
    for x, y, z, r in [(0, 0, -1, 0), (1001, 0, 500, 0), (0, 0, 1001, 0), (0, -1001, 500, 0)]:
        server._manual_control(None, peer, m.MAVLink_manual_control_message(1, x, y, z, r, 0))
    assert server.counts["rc_refused"] == 7 and sent[-1].text == "MANUAL_CONTROL: z -1 not 0..1000"
    server._manual_control(None, peer, m.MAVLink_manual_control_message(2, 0, 0, 1000, 0, 0))   # not for us
    assert server.counts["not_for_us"] == 1 and ap.sticks.pwm[2] == 1200
    server._manual_control(None, peer, m.MAVLink_manual_control_message(1, 1000, 32767, 0, -1000, 0))
    assert ap.sticks.pwm == (1500, 1000, 1000, 1000) and server.counts["rc_inputs"] == 2


def test_server_ignores_overrides_when_rc_override_time_is_0(autopilot_server):
    server, ap, store = autopilot_server
    store.set("RC_OVERRIDE_TIME", 0)
    server._rc_override(None, Peer(), m.MAVLink_rc_channels_override_message(1, 1, 1500, 1500, 1000, 1500,
                                                                               *([0] * 14)))
    assert ap.sticks is None and not ap.rc_seen
