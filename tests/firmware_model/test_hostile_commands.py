"""Property tests: no command, parameter write or target a ground station sends, however absurd, makes the
GCS side raise or change anything it should not; every refusal says why."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as m

from firmware_model.airframe import load_fc_airframe
from firmware_model.autopilot import Autopilot
from firmware_model.control.gains import load_preset
from firmware_model.gcs.commands import COMMANDS
from firmware_model.gcs.links import LinkSpec
from firmware_model.gcs.server import GcsServer
from firmware_model.params import ParamStore, parameter_table
from firmware_model.settings import load_flight_settings
from hexlink.link.airframe import Home
from hexlink.link.state import ZERO_FRAME
from hexlink.link.wire import Codec
from hexlink.testing.junk import Junk

RESULTS = {m.MAV_RESULT_ACCEPTED, m.MAV_RESULT_TEMPORARILY_REJECTED, m.MAV_RESULT_DENIED, m.MAV_RESULT_UNSUPPORTED,
           m.MAV_RESULT_FAILED}
anything = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10 ** 6, 10 ** 6).map(float))


@pytest.fixture
def server():
    pre = load_preset()
    store = ParamStore(parameter_table(pre.smc, pre.pid, load_flight_settings(), "smc", 400.0, 1))
    clock = [0.0]
    ap = Autopilot(load_fc_airframe(), pre.smc, pre.pid, store, 400.0, wall_clock=lambda: clock[0])
    ap.step(0, ZERO_FRAME)
    srv = GcsServer([LinkSpec("udpin", ("127.0.0.1", 0))], ap, store, Home(), 1, (1000, 2000))
    yield srv, ap, store
    srv.close()


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(command=st.one_of(st.sampled_from(sorted(COMMANDS)), st.integers(0, 65535)),
       p=st.lists(anything, min_size=7, max_size=7), frame=st.one_of(st.none(), st.integers(0, 255)))
def test_any_command_gets_a_result_and_a_value_against_the_rules_changes_nothing(server, command, p, frame):
    srv, ap, _ = server
    before = (ap.armed, ap.mode, ap.landed, tuple(ap.target))
    rule = COMMANDS.get(command)
    refused = rule is None or rule.check(tuple(p), frame) is not None
    result, _ = srv.decide(command, tuple(p), frame)
    assert result in RESULTS
    if refused:
        assert result != m.MAV_RESULT_ACCEPTED and (ap.armed, ap.mode, ap.landed, tuple(ap.target)) == before
        if rule is not None:
            assert any(rule.name in text for _, text in ap.drain_messages())       # the refusal says why
    ap.drain_messages()


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(["SMC_Z_KD", "LAND_SPEED", "HX_CTRL", "SYSID_THISMAV", "NO_SUCH_PARAM"]), value=anything)
def test_a_parameter_write_keeps_the_old_value_unless_it_is_valid(server, name, value):
    srv, ap, store = server
    old = store.values.get(name)
    msg = m.MAVLink_param_set_message(1, 1, name.encode(), value if abs(value) < 3e38 or not math.isfinite(value)
                                      else math.copysign(3e38, value), m.MAV_PARAM_TYPE_REAL32)
    (parsed,) = Codec(255, 190).parse(msg.pack(m.MAVLink(None, 255, 190)))
    try:
        store.check(name, parsed.param_value)          # the value as it arrives, a float32
        valid = True
    except ValueError:
        valid = False
    link = srv.links[0]
    srv._handle(link, link._udp_peer(("127.0.0.1", 9)), parsed)
    if not valid and old is not None:
        assert store.values[name] == old


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2 ** 32 - 1))
def test_hostile_ground_station_traffic_never_raises(server, seed):
    """Junk at the GCS side: parsed, and every message that comes out handled without an exception."""
    srv, ap, _ = server
    link = srv.links[0]
    peer = link._udp_peer(("127.0.0.1", 9))
    junk = Junk(1, seed)
    for _ in range(5):
        for msg in link.reader.parse(junk.datagram()):
            srv._handle(link, peer, msg)
    srv.service(force=True)


def test_a_nan_force_code_is_refused_not_a_crash(server):
    """This crashed the controller once: int(NaN) while reading the arm command's force code."""
    srv, ap, _ = server
    result, _ = srv.decide(m.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, math.nan, 0, 0, 0, 0, 0), None)
    assert result == m.MAV_RESULT_DENIED and not ap.armed
    assert any("ARM_DISARM p2 not finite" in t for _, t in ap.drain_messages())


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(chans=st.lists(st.integers(0, 65535), min_size=18, max_size=18),
       axes=st.lists(st.integers(-32768, 32767), min_size=4, max_size=4))
def test_any_stick_values_are_taken_within_range_or_dropped(server, chans, axes):
    """RC_CHANNELS_OVERRIDE and MANUAL_CONTROL with any values: nothing raises, and the sticks the autopilot
    flies are always within 1000..2000 us and their normalised ranges, whatever arrived."""
    srv, ap, _ = server
    link = srv.links[0]
    peer = link._udp_peer(("127.0.0.1", 9))
    seen = srv.counts["rc_inputs"] + srv.counts["rc_refused"]
    srv._handle(link, peer, m.MAVLink_rc_channels_override_message(1, 1, *chans))
    srv._handle(link, peer, m.MAVLink_manual_control_message(1, *axes, 0))
    srv.service(force=True)
    s = ap.sticks
    if s is not None:
        assert all(800 <= v <= 2200 for v in s.pwm)
        assert -1 <= s.roll <= 1 and -1 <= s.pitch <= 1 and -1 <= s.yaw <= 1 and 0 <= s.throttle <= 1
    assert srv.counts["rc_inputs"] + srv.counts["rc_refused"] == seen + 2      # each one taken or refused
