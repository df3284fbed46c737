"""MISSION_ITEM(_INT) with current 2 (a GUIDED goto) and 3 (an altitude change), and DO_SET_HOME (the command and
the mission item) with the HOME_POSITION that follows: the real GCS server on a UDP socket on 127.0.0.1 in front of
the real autopilot, flown in-process with the simulator in lockstep (tests/firmware_model/test_autopilot.py's
Rig)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as m

from firmware_model.gcs.links import LinkSpec
from firmware_model.gcs.server import GcsServer
from firmware_model.geodesy import local_to_global
from firmware_model.interface import Mode
from firmware_model.mission import items as mi
from tests.firmware_model.plan_rig import ACCEPTED, auto_rig, disarmed, fly, mission, takeoff
from tests.firmware_model.test_autopilot import Rig
from tests.firmware_model.test_mission_protocol import HOME, SYS, Gcs, download, item, lat_lon

ERROR = mi.ERROR


class HomeGcs(Gcs):
    KINDS = (*Gcs.KINDS, "HOME_POSITION")


@pytest.fixture
def pair():
    """A Rig hovering at 6 m in GUIDED over home, its autopilot behind a real GCS server, and a ground station."""
    made = []

    def build(hover: bool = True, **params: float):
        rig = Rig(**params)
        if hover:
            rig.take_off(6.0, 8.0)
        else:
            rig.tick()
        server = GcsServer([LinkSpec("udpin", ("127.0.0.1", 0))], rig.ap, rig.store, HOME, SYS, (1000, 2000))
        gcs = HomeGcs(server)
        made.append((server, gcs))
        gcs.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))   # known to it
        gcs.pump()
        gcs.got.clear()
        return rig, server, gcs
    yield build
    for server, gcs in made:
        gcs.close()
        server.close()


def guided(seq=0, current=2, command=mi.NAV_WAYPOINT, north=10.0, east=5.0, z=8.0, **kw):
    return item(seq, command, north=north, east=east, z=z, current=current, **kw)


def _ack(gcs: Gcs) -> int:
    return gcs.expect("MISSION_ACK", mission_type=mi.MISSION).type


# --- current 2: a GUIDED goto ------------------------------------------------------------------------------

def test_a_guided_goto_item_flies_there_is_acked_and_never_stored(pair):
    rig, server, gcs = pair()
    gcs.send(guided())
    assert _ack(gcs) == mi.ACCEPTED
    assert rig.ap.status().target == pytest.approx((10.0, -5.0, 8.0), abs=0.02)          # degE7: about 1 cm
    fly(rig, 12.0)
    assert math.dist(rig.f[:3], (10.0, -5.0, 8.0)) < 0.3
    assert rig.ap.mission.items == () and len(download(gcs, mi.MISSION)) == 1     # the plan: home only
    assert server.counts["mission_guided"] == 1 and server.counts["mission_refused"] == 0
    # the old float MISSION_ITEM the same way, latitude and longitude in degrees
    lat, lon = lat_lon(-4.0, 2.0)
    gcs.send(m.MAVLink_mission_item_message(SYS, 1, 0, mi.GLOBAL_RELATIVE_ALT, mi.NAV_WAYPOINT, 2, 1, 0, 0, 0, 0,
                                            lat / 1e7, lon / 1e7, 5.0, mi.MISSION))
    assert _ack(gcs) == mi.ACCEPTED
    assert rig.ap.status().target == pytest.approx((-4.0, -2.0, 5.0), abs=0.5)      # float32 degrees


@pytest.mark.parametrize(("case", "msg", "result", "why"), [
    ("another command", guided(command=mi.NAV_LOITER_UNLIM), ERROR, "Guided: command 17 not taken"),
    ("a local frame", guided(frame=mi.LOCAL_NED), mi.UNSUPPORTED_FRAME, "Guided: item 0: frame 1 unsupported"),
    ("a NaN param1", guided(p=(math.nan, 0, 0, 0)), mi.INVALID_PARAM[1], "Guided: item 0: param1 nan"),
    ("a latitude beyond 90", guided(xy=(910_000_000, 0)), mi.INVALID_PARAM[5], "Guided: item 0: latitude 91"),
    ("too high", guided(z=2000.0), ERROR, "Guided: target out of range"),
    ("outside the fence", guided(north=40.0, east=0.0), ERROR, "Guided: destination outside the fence"),
])
def test_a_guided_goto_item_refused_keeps_the_target(pair, case, msg, result, why):
    rig, server, gcs = pair(FENCE_ENABLE=1, FENCE_TYPE=2, FENCE_RADIUS=30)
    before = rig.ap.status().target
    gcs.send(msg)
    assert _ack(gcs) == result
    assert any(t.startswith(why) for t in gcs.said), gcs.said               # said before the ack
    assert rig.ap.status().target == before and rig.ap.mission.items == ()


def test_a_guided_goto_item_outside_guided_flight_is_refused(pair):
    rig, server, gcs = pair(hover=False)
    gcs.send(guided())
    assert _ack(gcs) == ERROR and "Guided: mission item needs GUIDED (mode is STABILIZE)" in gcs.said
    assert rig.ap.set_mode(Mode.GUIDED) == ACCEPTED and rig.ap.arm() == ACCEPTED      # GUIDED, on the ground
    gcs.send(guided())
    assert _ack(gcs) == ERROR and "Guided: take off in GUIDED first" in gcs.said
    assert rig.ap.status().target[:2] == pytest.approx(rig.f[:2], abs=0.05)


def test_current_2_in_a_fence_or_rally_upload_is_an_ordinary_item(pair):
    """ArduPilot takes current 2 and 3 as requests only for MISSION items; a FENCE item without an upload is ERROR."""
    rig, server, gcs = pair()
    gcs.send(guided(command=mi.FENCE_RETURN_POINT, mission_type=mi.FENCE))
    assert gcs.expect("MISSION_ACK", mission_type=mi.FENCE).type == ERROR
    assert server.counts["mission_guided"] == 0


# --- current 3: the altitude only --------------------------------------------------------------------------

def test_an_altitude_change_item_moves_only_the_guided_targets_altitude(pair):
    rig, server, gcs = pair()
    assert rig.ap.set_position_target(3.0, 2.0, 6.0) == ACCEPTED
    gcs.send(guided(current=3, north=50.0, east=50.0, z=11.0))
    assert _ack(gcs) == mi.ACCEPTED
    assert rig.ap.status().target == pytest.approx((3.0, 2.0, 11.0))
    fly(rig, 8.0)
    assert rig.f[2] == pytest.approx(11.0, abs=0.2)
    assert rig.ap.set_mode(Mode.LOITER) == ACCEPTED
    gcs.send(guided(current=3, z=4.0))
    assert _ack(gcs) == ERROR and "Guided: altitude change needs GUIDED (mode is LOITER)" in gcs.said
    assert rig.ap.status().target[2] == pytest.approx(rig.f[2], abs=0.2)


# --- DO_SET_HOME and HOME_POSITION -------------------------------------------------------------------------

def _home_position(gcs: Gcs):
    return gcs.expect("HOME_POSITION", seconds=0.5)


def _command_long(gcs: Gcs, command: int, *p: float) -> int:
    gcs.send(m.MAVLink_command_long_message(SYS, 1, command, 0, *(tuple(p) + (0.0,) * (7 - len(p)))))
    return gcs.expect("COMMAND_ACK", command=command).result


def test_do_set_home_here_moves_home_position_item_0_rtl_and_the_fence_centre(pair):
    rig, server, gcs = pair(FENCE_ENABLE=1, FENCE_TYPE=2, FENCE_RADIUS=30, RTL_ALT=600)
    assert rig.ap.set_position_target(25.0, 0.0, 6.0) == ACCEPTED
    fly(rig, 10.0)
    here = (rig.ap.frame.x, rig.ap.frame.y, rig.ap.frame.z)    # where the autopilot knows it is
    assert _command_long(gcs, m.MAV_CMD_DO_SET_HOME, 1.0) == m.MAV_RESULT_ACCEPTED
    hp = _home_position(gcs)                                            # at once, before the next 1 Hz stream
    lat, lon, alt = local_to_global(HOME, *here)
    assert (hp.latitude, hp.longitude, hp.altitude) == (round(lat * 1e7), round(lon * 1e7), round(alt * 1000))
    assert (hp.x, hp.y, hp.z) == pytest.approx((here[0], -here[1], -here[2]))
    home_item = download(gcs, mi.MISSION)[0]
    assert (home_item.x, home_item.y) == (round(lat * 1e7), round(lon * 1e7))
    assert home_item.z == pytest.approx(alt, abs=1e-3)
    assert rig.ap.set_position_target(50.0, 0.0, 6.0) == ACCEPTED       # 25 m from the new home: inside its circle
    assert rig.ap.set_mode(Mode.RTL) == ACCEPTED
    flight = fly(rig, 60.0, until=disarmed)
    assert math.hypot(flight.samples[-1].f[0] - here[0], flight.samples[-1].f[1] - here[1]) < 0.5


@pytest.mark.parametrize(("frame", "z", "want_z"), [(m.MAV_FRAME_GLOBAL_INT, HOME.altitude_amsl_m + 3.0, 3.0),
                                                    (m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 2.0, 2.0)])
def test_do_set_home_at_a_location_by_command_int_and_command_long(pair, frame, z, want_z):
    rig, server, gcs = pair()
    x, y = lat_lon(-12.0, 7.0)
    gcs.send(m.MAVLink_command_int_message(SYS, 1, frame, m.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0, 0, x, y, z))
    assert gcs.expect("COMMAND_ACK", command=m.MAV_CMD_DO_SET_HOME).result == m.MAV_RESULT_ACCEPTED
    assert rig.ap.home_offset == pytest.approx((-12.0, -7.0, want_z), abs=0.02)
    hp = _home_position(gcs)
    assert (hp.latitude, hp.longitude) == pytest.approx((x, y), abs=2) and hp.altitude == round(
        (HOME.altitude_amsl_m + want_z) * 1000)
    lat, lon = lat_lon(5.0, 5.0)
    assert _command_long(gcs, m.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat / 1e7, lon / 1e7,
                         HOME.altitude_amsl_m + 1.0) == m.MAV_RESULT_ACCEPTED            # p7 above sea level
    assert rig.ap.home_offset == pytest.approx((5.0, -5.0, 1.0), abs=0.5)     # COMMAND_LONG's float32 degrees


def test_do_set_home_refusals_leave_home(pair):
    rig, server, gcs = pair()
    lat, lon = lat_lon(0.0, 0.0)
    assert _command_long(gcs, m.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat / 1e7 + 1.0, lon / 1e7, 600.0) == \
        m.MAV_RESULT_FAILED                                                  # 111 km away
    assert "Home: more than 50 km from the origin" in gcs.said
    assert _command_long(gcs, m.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 95.0, 0.0, 600.0) == m.MAV_RESULT_DENIED
    assert _command_long(gcs, m.MAV_CMD_DO_SET_HOME, 0.5) == m.MAV_RESULT_DENIED
    gcs.send(m.MAVLink_command_int_message(SYS, 1, m.MAV_FRAME_LOCAL_NED, m.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0, 0,
                                           *lat_lon(3.0, 3.0), 0.0))
    assert gcs.expect("COMMAND_ACK", command=m.MAV_CMD_DO_SET_HOME).result == m.MAV_RESULT_DENIED
    assert rig.ap.home_offset == (0.0, 0.0, 0.0)


def test_a_missions_do_set_home_sends_home_position_at_once(pair):
    rig, server, gcs = pair(hover=False)
    fresh = auto_rig(mission(takeoff(5.0), (mi.NAV_WAYPOINT, 8.0, 4.0, 5.0), (mi.DO_SET_HOME, None, None, 0.0, (1,)),
                             (mi.NAV_WAYPOINT, 0.0, 0.0, 5.0)))
    server.flight = server.mission.flight = fresh.ap
    flight = fly(fresh, 40.0, until_reached=4)
    assert fresh.ap.home_offset[:2] == pytest.approx((8.0, 4.0), abs=2.1)   # here when the item ran
    hp = _home_position(gcs)
    lat, lon, _ = local_to_global(HOME, *fresh.ap.home_offset)
    assert (hp.latitude, hp.longitude) == (round(lat * 1e7), round(lon * 1e7))
    assert flight.reached_seqs[-1] == 4
