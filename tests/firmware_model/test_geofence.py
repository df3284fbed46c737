"""The geofence (firmware_model.geofence, the autopilot's fence tick) flown in-process with the Rig: each fence
crossed in AUTO (whose legs ArduCopter does not fence-check) with each FENCE_ACTION, the breach record that
FENCE_STATUS reports, the texts, recovery, the backup fences, the pre-arm check, GUIDED targets outside refused,
DO_FENCE_ENABLE, and that a disabled fence costs nothing and changes nothing."""

from __future__ import annotations

import math

import pytest

from firmware_model import geofence
from firmware_model.gcs import telemetry as tm
from firmware_model.geofence import ALT_MIN
from firmware_model.interface import Landed, Mode, Result
from firmware_model.mission.items import (
    FENCE,
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_POLYGON_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    FENCE_RETURN_POINT,
    MISSION,
    NAV_WAYPOINT,
    PlanItem,
)
from tests.firmware_model.plan_rig import ACCEPTED, auto_rig, disarmed, fly, item, mission, takeoff
from tests.firmware_model.test_autopilot import Rig

TICK = 1 / 400
WP = NAV_WAYPOINT


def square(command: int, x0: float, x1: float, y0: float, y1: float, first: int = 0) -> tuple[PlanItem, ...]:
    corners = ((x0, y0), (x1, y0), (x1, y1), (x0, y1))
    return tuple(item(first + k, command, x, y, 0.0, (4,)) for k, (x, y) in enumerate(corners))


def circle(command: int, x: float, y: float, r: float, seq: int = 0) -> tuple[PlanItem, ...]:
    return (item(seq, command, x, y, 0.0, (r,)),)


# name: (parameters, FENCE plan, where the mission flies, how far beyond the fence a position is, breach_type, name)
CROSSINGS = {
    "max altitude": ({"FENCE_TYPE": 1, "FENCE_ALT_MAX": 12}, (), (0.0, 0.0, 16.0), lambda f: f[2] - 12.0, 2,
                     "Max Alt fence"),
    "circle": ({"FENCE_TYPE": 2, "FENCE_RADIUS": 30}, (), (40.0, 0.0, 5.0), lambda f: math.hypot(f[0], f[1]) - 30,
               3, "Circle fence"),
    "inclusion polygon": ({"FENCE_TYPE": 4}, square(FENCE_POLYGON_INCLUSION, -15, 15, -15, 15), (25.0, 0.0, 5.0),
                          lambda f: f[0] - 15.0, 3, "Polygon fence"),
    "exclusion polygon": ({"FENCE_TYPE": 4}, square(FENCE_POLYGON_EXCLUSION, 10, 20, -5, 5), (25.0, 0.0, 5.0),
                          lambda f: f[0] - 10.0, 3, "Polygon fence"),
    "inclusion circle": ({"FENCE_TYPE": 4}, circle(FENCE_CIRCLE_INCLUSION, 0, 0, 12), (25.0, 0.0, 5.0),
                         lambda f: math.hypot(f[0], f[1]) - 12.0, 3, "Polygon fence"),
    "exclusion circle": ({"FENCE_TYPE": 4}, circle(FENCE_CIRCLE_EXCLUSION, 18, 0, 6), (25.0, 0.0, 5.0),
                         lambda f: 6.0 - math.hypot(f[0] - 18, f[1]), 3, "Polygon fence"),
    # the floor enables itself at FENCE_ALT_MIN + FENCE_MARGIN (4 m) in the takeoff, then the waypoint goes under it
    "min altitude": ({"FENCE_TYPE": 8, "FENCE_ALT_MIN": 2}, (), (0.0, 0.0, 0.5), lambda f: 2.0 - f[2], 1,
                     "Min Alt fence"),
}
# FENCE_ACTION -> the mode after a breach in flight (3 SmartRTL: its RTL fallback; 4 Brake, 5 SmartRTL: LAND)
ACTIONS = {0: Mode.AUTO, 1: Mode.RTL, 2: Mode.LAND, 3: Mode.RTL, 4: Mode.LAND, 5: Mode.LAND}


def crossing_rig(case: str, action: int, **params: float) -> Rig:
    fence_params, plan, to, *_ = CROSSINGS[case]
    return auto_rig(mission(takeoff(5.0), (WP, *to)), plan, FENCE_ENABLE=1, FENCE_ACTION=action, RTL_ALT=800,
                    **{**fence_params, **params})


# Every fence with one action and every action with one fence (the full cross, 36 flights, costs 20 s of CPU in
# each run for little: the action does not depend on which fence was crossed, and the crossing not on the action).
PAIRS = [(case, sorted(ACTIONS)[i % len(ACTIONS)]) for i, case in enumerate(sorted(CROSSINGS))]
assert {a for _, a in PAIRS} == set(ACTIONS) and {c for c, _ in PAIRS} == set(CROSSINGS)


@pytest.mark.parametrize(("case", "action"), PAIRS)
def test_each_fence_is_breached_on_its_line_and_fence_action_is_taken(case, action):
    _, _, to, beyond, breach_type, name = CROSSINGS[case]
    rig = crossing_rig(case, action)
    assert rig.ap.status().fence == (False, 0, 0, 0.0)
    flight = fly(rig, 40.0, until=lambda s: rig.ap.fence.breaches != 0)
    breach = flight.first(f"{name} breached")
    assert breach.t == flight.samples[-1].t
    assert 0.0 <= beyond(breach.f) < 0.03                                # on the line (one tick past it at most)
    assert rig.ap.status().fence == (True, 1, breach_type, pytest.approx(breach.t - TICK))
    assert rig.ap.mode == ACTIONS[action]
    after = fly(rig, 10.0 if ACTIONS[action] == Mode.RTL else 3.0)
    if action == 0:                                                      # report only: the mission flies on
        assert rig.ap.mode == Mode.AUTO and beyond(after.samples[-1].f) > 1.0
    elif ACTIONS[action] == Mode.LAND:                                   # landing where it is
        assert after.samples[-1].f[5] < -0.3 and rig.ap.landed == Landed.LANDING
    else:                                                                # on its way home, back inside
        assert beyond(after.samples[-1].f) < 0.0 and after.first("Fence breach cleared")
    assert rig.ap.status().fence.breach_count == 1


def test_back_inside_the_breach_clears_and_rtl_lands_home():
    rig = crossing_rig("circle", 1)
    flight = fly(rig, 120.0, until=disarmed)
    breached, cleared = flight.first("Circle fence breached"), flight.first("Fence breach cleared")
    assert breached.t < cleared.t and 29.9 < math.hypot(*cleared.f[:2]) < 30.0
    assert rig.ap.status().fence == (False, 1, 0, pytest.approx(breached.t - TICK))
    last = flight.samples[-1]
    assert not last.armed and math.hypot(last.f[0], last.f[1]) < 0.5


@pytest.mark.parametrize(("case", "to", "lines"), [("circle", (75.0, 0.0, 5.0), (30.0, 50.0, 70.0)),
                                                   ("max altitude", (0.0, 0.0, 36.0), (12.0, 32.0))])
def test_twenty_metres_further_out_is_a_new_breach(case, to, lines):
    """ArduPilot's backup fences: report only, a vehicle flying on is breached again 20 m beyond each breach."""
    fence_params, plan, _, beyond, _, name = CROSSINGS[case]
    rig = auto_rig(mission(takeoff(5.0), (WP, *to)), plan, FENCE_ENABLE=1, FENCE_ACTION=0, **fence_params)
    flight = fly(rig, 60.0)
    hits = flight.said(f"{name} breached")
    where = [math.hypot(*e.f[:2]) if case == "circle" else e.f[2] for e in hits]
    assert where == [pytest.approx(line, abs=0.05) for line in lines]
    assert rig.ap.status().fence.breach_count == len(lines) and rig.ap.status().fence.breached


def test_more_than_100_m_out_always_lands():
    for far, mode in ((125.0, Mode.RTL), (140.0, Mode.LAND)):
        rig = Rig(FENCE_TYPE=2, FENCE_RADIUS=30, FENCE_ACTION=1, WPNAV_SPEED=1000)
        rig.take_off(5.0, 6.0)
        assert rig.ap.set_position_target(far, 0.0, 5.0) == ACCEPTED    # no fence yet
        fly(rig, 40.0, until=lambda s, far=far: s.f[0] > far - 0.2 and abs(s.f[3]) < 0.1)
        assert rig.ap.fence_enable(True) == ACCEPTED                     # DO_FENCE_ENABLE: breached at once
        fly(rig, 0.01)
        assert rig.ap.mode == mode, far


def test_a_new_breach_on_the_ground_disarms_unless_report_only():
    for action, armed in ((1, False), (0, True)):
        rig = Rig(FENCE_TYPE=4, FENCE_ACTION=action)
        rig.tick()
        rig.ap.set_plan(FENCE, square(FENCE_POLYGON_INCLUSION, 10, 20, -5, 5))   # home outside it
        assert rig.ap.set_mode(Mode.GUIDED) == ACCEPTED and rig.ap.arm() == ACCEPTED   # FENCE_ENABLE 0
        rig.ap.drain_messages()
        rig.ap.fence_enable(True)
        flight = fly(rig, 0.1)
        assert rig.ap.armed == armed and not flight.said("Polygon fence breached")    # not said on the ground
        assert rig.ap.status().fence.breached


def test_prearm_refuses_arming_outside_the_fence():
    rig = Rig(FENCE_ENABLE=1, FENCE_TYPE=4)
    rig.tick()
    rig.ap.set_plan(FENCE, square(FENCE_POLYGON_INCLUSION, 10, 20, -5, 5))
    rig.tick()
    assert rig.ap.set_mode(Mode.GUIDED) == ACCEPTED
    assert rig.ap.arm() == Result("failed", "PreArm: Vehicle breaching Polygon fence")
    assert not rig.ap.status().prearm_ok and rig.ap.status().fence.breached
    rig.ap.drain_messages()
    assert rig.ap.run_prearm_checks() == ACCEPTED
    assert (4, "PreArm: Vehicle breaching Polygon fence") in rig.ap.drain_messages()
    rig.ap.set_plan(FENCE, square(FENCE_POLYGON_INCLUSION, -10, 20, -5, 5))   # now home is inside
    rig.tick()
    assert rig.ap.status().fence.breached is False and rig.ap.arm() == ACCEPTED


def test_prearm_refuses_a_fence_enabled_with_none_to_fly():
    rig = Rig(FENCE_ENABLE=1, FENCE_TYPE=4)                             # the polygon fence, and no FENCE plan
    rig.tick()
    assert rig.ap.set_mode(Mode.GUIDED) == ACCEPTED
    assert rig.ap.arm() == Result("failed", "PreArm: Fences enabled, but none selected")
    rig.store.set("FENCE_TYPE", 6)
    assert rig.ap.arm() == ACCEPTED                                     # the circle around home flies


@pytest.mark.parametrize(("params", "plan", "outside", "inside"), [
    ({"FENCE_TYPE": 1, "FENCE_ALT_MAX": 10}, (), (0.0, 0.0, 10.5), (0.0, 0.0, 10.0)),
    ({"FENCE_TYPE": 2, "FENCE_RADIUS": 30}, (), (21.3, 21.3, 5.0), (21.0, 21.0, 5.0)),
    ({"FENCE_TYPE": 4}, square(FENCE_POLYGON_INCLUSION, -15, 15, -15, 15), (0.0, 15.5, 5.0), (0.0, 14.5, 5.0)),
    ({"FENCE_TYPE": 4}, square(FENCE_POLYGON_EXCLUSION, 5, 10, -5, 5), (7.0, 0.0, 5.0), (4.5, 0.0, 5.0)),
    ({"FENCE_TYPE": 4}, circle(FENCE_CIRCLE_INCLUSION, 0, 0, 12), (12.5, 0.0, 5.0), (11.5, 0.0, 5.0)),
], ids=["altitude", "circle", "inclusion polygon", "exclusion polygon", "inclusion circle"])
def test_a_guided_target_outside_the_fence_is_refused_and_the_target_kept(params, plan, outside, inside):
    rig = Rig(FENCE_ENABLE=1, **params)
    rig.tick()
    rig.ap.set_plan(FENCE, plan)
    rig.take_off(4.0, 6.0)
    before = rig.ap.status().target
    assert rig.ap.set_position_target(*outside) == Result("failed", "Guided: destination outside the fence")
    assert rig.ap.status().target == before
    assert rig.ap.set_position_target(*inside) == ACCEPTED and rig.ap.status().target == inside
    rig.ap.fence_enable(False)                                          # DO_FENCE_ENABLE 0: nothing checked
    assert rig.ap.set_position_target(*outside) == ACCEPTED and rig.ap.status().fence is None


def test_rtl_stays_below_the_altitude_fence_less_its_margin():
    rig = Rig(FENCE_ENABLE=1, FENCE_TYPE=1, FENCE_ALT_MAX=12, FENCE_MARGIN=3, RTL_ALT=3000)
    rig.take_off(5.0, 6.0)
    rig.ap.set_position_target(8.0, 0.0, 5.0)
    rig.run(6.0)
    assert rig.ap.set_mode(Mode.RTL) == ACCEPTED
    flight = fly(rig, 60.0, until=disarmed)
    assert max(s.f[2] for s in flight.samples) == pytest.approx(9.0, abs=0.3)   # 12 - 3, not RTL_ALT's 30
    assert not flight.said("Max Alt fence breached")


def test_fence_enable_turns_it_on_and_off_until_the_parameter_is_set_again():
    rig = Rig(FENCE_TYPE=2)
    rig.tick()
    assert rig.ap.status().fence is None and not rig.ap.fence.active
    assert rig.ap.fence_enable(True) == ACCEPTED
    assert rig.ap.status().fence == (False, 0, 0, 0.0) and rig.store.get("FENCE_ENABLE") == 0   # not stored
    rig.store.set("FENCE_ENABLE", 1)
    rig.store.set("FENCE_ENABLE", 0)                                    # the parameter rules again
    assert rig.ap.status().fence is None


# --- a fence that is off costs nothing and changes nothing -----------------------------------------------------

def _guided_flight(rig: Rig) -> list:
    out = rig.take_off(5.0, 5.0)
    rig.ap.set_position_target(12.0, -6.0, 7.0)
    out += rig.run(8.0)
    rig.ap.set_mode(Mode.RTL)
    return out + rig.run(30.0)


def test_a_disabled_fence_is_never_checked(monkeypatch):
    calls = []
    monkeypatch.setattr(geofence.Geofence, "check", lambda self, *a: calls.append(a) or 0)
    rig = Rig(FENCE_ENABLE=0)
    rig.tick()
    rig.ap.set_plan(FENCE, square(FENCE_POLYGON_INCLUSION, -50, 50, -50, 50))
    _guided_flight(rig)
    assert calls == []
    rig.ap.fence_enable(True)
    rig.tick()
    assert len(calls) == 1                                              # enabled: once a tick


def test_plans_that_are_not_flown_leave_a_flight_bit_for_bit_the_same():
    plain = Rig()
    plain.tick()
    rig = Rig(FENCE_ENABLE=1, FENCE_RADIUS=500)                         # a fence never reached
    rig.tick()
    rig.ap.set_plan(FENCE, square(FENCE_POLYGON_INCLUSION, -90, 90, -90, 90))
    rig.ap.set_plan(MISSION, mission(takeoff(5.0), (WP, 3.0, 3.0, 5.0)))   # loaded, never flown (no AUTO)
    assert rig.ap.fence.active
    assert [(s.f, s.u, s.mode) for s in _guided_flight(rig)] == [(s.f, s.u, s.mode) for s in _guided_flight(plain)]


# --- the minimum-altitude fence (the floor) -------------------------------------------------------------------

def _floor_rig(**params: float) -> Rig:
    rig = Rig(**{"FENCE_ENABLE": 1, "FENCE_TYPE": 8, "FENCE_ALT_MIN": 4, "FENCE_MARGIN": 2, **params})
    rig.tick()
    return rig


def test_the_floor_enables_itself_once_fence_margin_above_fence_alt_min():
    rig = _floor_rig()
    assert not rig.ap.fence.in_force & ALT_MIN                          # on the ground: never in force
    assert rig.ap.set_mode(Mode.GUIDED) == ACCEPTED and rig.ap.arm() == ACCEPTED   # 0 m is below the 4 m floor
    rig.ap.takeoff(10.0)
    flight = fly(rig, 12.0)
    on = flight.first("Min Alt fence enabled (auto enable)")
    assert len(flight.said(on.what)) == 1
    assert 6.0 <= on.f[2] < 6.03                                        # FENCE_ALT_MIN + FENCE_MARGIN, one tick on
    assert rig.ap.status().fence == (False, 0, 0, 0.0)
    assert rig.ap.fence.in_force & ALT_MIN
    # in force: a GUIDED target below the floor is refused, one above it taken
    assert rig.ap.set_position_target(0.0, 0.0, 3.5) == Result("failed", "Guided: destination outside the fence")
    assert rig.ap.set_position_target(0.0, 0.0, 4.5) == ACCEPTED


@pytest.mark.parametrize(("action", "mode"), [(1, Mode.RTL), (2, Mode.LAND)])
def test_below_the_floor_is_a_breach_that_takes_fence_action_and_fence_status_says_min_alt(action, mode):
    rig = crossing_rig("min altitude", action)
    flight = fly(rig, 40.0, until=lambda s: rig.ap.fence.breaches != 0)
    breach = flight.first("Min Alt fence breached")
    assert flight.first("Min Alt fence enabled (auto enable)").t < breach.t
    assert 0.0 <= 2.0 - breach.f[2] < 0.03                              # on the line
    status = rig.ap.status()
    assert status.fence == (True, 1, 1, pytest.approx(breach.t - TICK))  # FENCE_BREACH_MINALT
    msg = tm.fence_status(status)
    assert (msg.breach_status, msg.breach_count, msg.breach_type) == (1, 1, 1)
    assert rig.ap.mode == mode
    after = fly(rig, 90.0, until=disarmed)
    assert not after.samples[-1].armed and after.first("Min Alt fence auto-disabled")
    assert not after.said("Min Alt fence breached")                     # landing: the floor is out of force
    assert rig.ap.status().fence.breach_count == 1 and not rig.ap.fence.in_force & ALT_MIN
    if mode == Mode.RTL:                                                # climbed back over it, then home and down
        assert after.first("Fence breach cleared").t < after.first("RTL: landing").t


def test_the_floor_is_out_of_force_while_landing_landed_and_disarmed():
    rig = _floor_rig()
    assert rig.ap.set_mode(Mode.GUIDED) == ACCEPTED and rig.ap.arm() == ACCEPTED
    rig.ap.takeoff(8.0)
    fly(rig, 10.0)
    assert rig.ap.fence.in_force & ALT_MIN
    assert rig.ap.set_mode(Mode.LAND) == ACCEPTED
    flight = fly(rig, 40.0, until=disarmed)
    off = flight.first("Min Alt fence auto-disabled")
    assert off.f[2] > 7.5                                               # as the landing began, not at the floor
    assert not flight.said("Min Alt fence breached") and rig.ap.status().fence == (False, 0, 0, 0.0)
    assert not rig.ap.armed
    fly(rig, 1.0)
    assert not rig.ap.fence.in_force & ALT_MIN                          # disarmed on the ground: still off
    assert rig.ap.set_mode(Mode.GUIDED) == ACCEPTED and rig.ap.arm() == ACCEPTED   # below the floor, armable


def test_the_floor_never_enables_itself_disarmed():
    rig = Rig(FENCE_ENABLE=1, FENCE_TYPE=8)                             # FENCE_ALT_MIN -10: the ground is 10 m over
    flight = fly(rig, 1.0)
    assert not rig.ap.fence.in_force & ALT_MIN and not flight.said("Min Alt fence enabled (auto enable)")
    rig.ap.set_mode(Mode.GUIDED)
    rig.ap.arm()
    flight = fly(rig, 0.1)
    assert not rig.ap.fence.in_force & ALT_MIN                          # armed on the ground: landed, still off
    rig.ap.takeoff(3.0)
    flight = fly(rig, 2.0)
    assert rig.ap.fence.in_force & ALT_MIN and flight.first("Min Alt fence enabled (auto enable)").f[2] < 0.1


def test_fence_enable_2_turns_only_the_floor_off_until_the_fence_is_enabled_again():
    rig = _floor_rig(FENCE_TYPE=9, FENCE_ALT_MAX=30)
    rig.ap.set_mode(Mode.GUIDED)
    rig.ap.arm()
    rig.ap.takeoff(8.0)
    fly(rig, 10.0)
    assert rig.ap.fence.in_force == 9
    assert rig.ap.fence_enable(2) == ACCEPTED                           # DO_FENCE_ENABLE 2
    flight = fly(rig, 1.0)
    assert rig.ap.fence.in_force == 1 and not flight.said("Min Alt fence enabled (auto enable)")
    assert rig.ap.set_position_target(0.0, 0.0, 3.0) == ACCEPTED        # below the floor: no longer refused
    assert rig.ap.fence_enable(True) == ACCEPTED
    flight = fly(rig, 0.1)
    assert rig.ap.fence.in_force == 9 and flight.first("Min Alt fence enabled (auto enable)")


@pytest.mark.parametrize(("params", "why"), [
    ({"FENCE_ALT_MAX": 20, "FENCE_ALT_MIN": 30}, "PreArm: FENCE_ALT_MAX < FENCE_ALT_MIN"),
    ({"FENCE_ALT_MIN": -150}, "PreArm: Invalid FENCE_ALT_MIN value"),
    ({"FENCE_ALT_MAX": 10, "FENCE_ALT_MIN": 5, "FENCE_MARGIN": 3}, "PreArm: FENCE_MARGIN too big"),
])
def test_prearm_refuses_floor_settings_arducopter_refuses(params, why):
    rig = Rig(FENCE_ENABLE=1, FENCE_TYPE=9, **params)
    rig.tick()
    assert rig.ap.set_mode(Mode.GUIDED) == ACCEPTED
    assert rig.ap.arm() == Result("failed", why)
    rig.store.set("FENCE_ENABLE", 0)                                    # no fence: no fence check
    assert rig.ap.arm() == ACCEPTED


def test_the_fence_return_point_is_kept_but_a_breach_returns_home_as_arducopter():
    """ArduCopter flies no fence return point (Plane does): the FENCE plan keeps it, RTL goes home."""
    plan = square(FENCE_POLYGON_INCLUSION, -15, 15, -15, 15) + (item(4, FENCE_RETURN_POINT, 10.0, 10.0, 8.0),)
    rig = auto_rig(mission(takeoff(5.0), (WP, 25.0, 0.0, 5.0)), plan, FENCE_ENABLE=1, FENCE_TYPE=4, FENCE_ACTION=1,
                   RTL_ALT=600)
    assert rig.ap.fence.return_point == (10.0, 10.0, 8.0)
    flight = fly(rig, 90.0, until=disarmed)
    assert flight.first("Polygon fence breached") and not flight.samples[-1].armed
    last = flight.samples[-1].f
    assert math.hypot(last[0], last[1]) < 0.5                           # home, not the return point
    assert max(s.f[2] for s in flight.samples) < 6.5                    # RTL_ALT 6 m, not the point's 8 m
