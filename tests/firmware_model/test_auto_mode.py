"""AUTO (firmware_model.modes.auto, firmware_model.mission_runner) flown in-process: the autopilot and the
rigid-body simulator in lockstep (tests/firmware_model/test_autopilot.py's Rig), missions given as PlanItems the way
the mission protocol hands them over (``set_plan``). NWU metres, x north, y west, z up; home at the origin."""

from __future__ import annotations

import math

import pytest

from firmware_model.airframe import load_fc_airframe
from firmware_model.flight import ControllerChoice, FlightCore, ScriptedFlight, build_law
from firmware_model.interface import Mode, Result
from firmware_model.mission.items import (
    CONDITION_DELAY,
    CONDITION_YAW,
    DO_CHANGE_SPEED,
    DO_JUMP,
    DO_SET_HOME,
    DO_SET_ROI,
    MISSION,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_TURNS,
    NAV_LOITER_UNLIM,
    NAV_RETURN_TO_LAUNCH,
    NAV_SPLINE_WAYPOINT,
    NAV_WAYPOINT,
)
from tests.firmware_model.plan_rig import ACCEPTED, HOME, auto_rig, disarmed, dist3, fly, mission, takeoff
from tests.firmware_model.test_autopilot import Rig

WP = NAV_WAYPOINT
TICK = 1 / 400


def speed(s) -> float:
    return math.hypot(s.f[3], s.f[4])


def between(flight, t0: float, t1: float):
    return [s for s in flight.samples if t0 < s.t <= t1]


# --- a whole mission ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("controller", ["smc", "pid"])
def test_takeoff_waypoints_and_land_fly_in_order_each_reached_within_wpnav_radius_then_disarm(controller):
    wps = {2: (12.0, 0.0, 5.0), 3: (12.0, 10.0, 8.0), 4: (0.0, 10.0, 5.0)}
    rig = auto_rig(mission(takeoff(5.0), (WP, *wps[2]), (WP, *wps[3]), (NAV_SPLINE_WAYPOINT, *wps[4]),
                           (NAV_LAND, 0.0, 0.0, 0.0)), HX_CTRL=1 if controller == "pid" else 0)
    flight = fly(rig, 90.0, until=disarmed)
    # every navigation item reached in order; LAND ends in touchdown, which disarms (ArduCopter reports no LAND)
    assert flight.reached_seqs == [1, 2, 3, 4]
    assert abs(flight.reached[0].f[2] - 5.0) < 0.4                      # the PID overshoots a takeoff 7%
    for event in flight.reached[1:]:
        assert dist3(event.f, *wps[event.what]) <= 2.0 + 0.02             # WPNAV_RADIUS 200 cm (+ one tick)
    assert [e.what for e in flight.texts if e.what.startswith("Mission: ")] == \
        ["Mission: 1 Takeoff", "Mission: 2 WP", "Mission: 3 WP", "Mission: 4 SplineWP", "Mission: 5 Land",
         "Mission: 1 Takeoff"]                                           # after disarming: back at the start
    assert [e.what for e in flight.texts if e.what.startswith("Reached")] == \
        ["Reached command #1", "Reached command #2", "Reached command #3", "Reached command #4"]
    last = flight.samples[-1]
    assert not last.armed and flight.first("Land complete: disarming")
    assert math.hypot(last.f[0], last.f[1]) < 0.5 and last.f[2] < 0.2   # landed at the LAND item's position
    assert flight.seqs == [1, 2, 3, 4, 5, 1]                             # Status.mission_seq item by item
    # the legs are GUIDED moves: the position loop at WPNAV_SPEED (3 m/s)
    assert max(speed(s) for s in flight.samples) < 3.0 + 0.3


@pytest.mark.parametrize("radius_cm", [100, 400])
def test_wpnav_radius_is_how_close_a_waypoint_counts_as_reached(radius_cm):
    rig = auto_rig(mission(takeoff(5.0), (WP, 15.0, 0.0, 5.0), (WP, 15.0, 15.0, 5.0)), WPNAV_RADIUS=radius_cm)
    flight = fly(rig, 30.0, until_reached=3)
    (event,) = [e for e in flight.reached if e.what == 2]
    r = radius_cm / 100.0
    assert r - 0.1 < dist3(event.f, 15.0, 0.0, 5.0) <= r + 0.02          # reached as it crosses the radius


def test_a_waypoint_holds_its_param1_whole_seconds_before_the_next_leg():
    def reached_at(hold: float):
        rig = auto_rig(mission(takeoff(5.0), (WP, 10.0, 0.0, 5.0, (hold,)), (WP, 10.0, 10.0, 5.0)))
        flight = fly(rig, 40.0, until_reached=3)
        (event,) = [e for e in flight.reached if e.what == 2]
        return event.t, between(flight, event.t - hold, event.t)

    t1, _ = reached_at(1.0)
    t3, held = reached_at(3.0)
    t37, _ = reached_at(3.7)
    assert t3 - t1 == pytest.approx(2.0, abs=TICK)        # the same flight until it stopped there, then held
    assert t37 == t3                                      # whole seconds, as ArduPilot stores param1
    assert all(dist3(s.f, 10.0, 0.0, 5.0) < 0.7 for s in held)   # it had stopped there (< 0.5 m/s)
    assert dist3(held[-1].f, 10.0, 0.0, 5.0) < 0.1


def test_a_waypoint_it_flies_on_from_is_reached_at_wpnav_radius_one_it_stops_at_when_there():
    flown_on = fly(auto_rig(mission(takeoff(5.0), (WP, 10.0, 0.0, 5.0), (WP, 10.0, 10.0, 5.0))), 30.0,
                   until_reached=2)
    stopped = fly(auto_rig(mission(takeoff(5.0), (WP, 10.0, 0.0, 5.0), (NAV_LAND, None, None))), 30.0,
                  until_reached=2)
    assert 1.9 < dist3(flown_on.reached[-1].f, 10.0, 0.0, 5.0) <= 2.02
    assert dist3(stopped.reached[-1].f, 10.0, 0.0, 5.0) < 0.7 and speed(stopped.samples[-1]) < 0.5


# --- the do commands -----------------------------------------------------------------------------------------

@pytest.mark.parametrize(("repeat", "laps"), [(0, 1), (1, 2), (2, 3)])
def test_do_jump_flies_the_block_again_param2_times(repeat, laps):
    rig = auto_rig(mission(takeoff(5.0), (WP, 6.0, 0.0, 5.0), (WP, 6.0, 6.0, 5.0),
                           (DO_JUMP, None, None, 0.0, (2, repeat)), (WP, 0.0, 0.0, 5.0)))
    flight = fly(rig, 120.0, until_reached=5)
    assert flight.reached_seqs == [1] + [2, 3] * laps + [5]
    assert [e.what for e in flight.texts if "Jump" in e.what] == [f"Mission: 4 Jump {k}/{repeat}"
                                                                  for k in range(1, laps)]


def test_do_jump_minus_one_repeats_for_ever():
    rig = auto_rig(mission(takeoff(5.0), (WP, 5.0, 0.0, 5.0), (WP, 5.0, 5.0, 5.0),
                           (DO_JUMP, None, None, 0.0, (2, -1)), (WP, 0.0, 0.0, 5.0)))
    flight = fly(rig, 90.0)
    assert flight.reached_seqs.count(2) >= 6 and 5 not in flight.reached_seqs
    assert rig.ap.mode == Mode.AUTO and rig.ap.armed


def test_do_change_speed_sets_the_horizontal_and_climb_speed_of_the_legs_after_it():
    rig = auto_rig(mission(takeoff(5.0), (WP, 20.0, 0.0, 5.0), (DO_CHANGE_SPEED, None, None, 0.0, (1, 1.5)),
                           (WP, 20.0, 20.0, 5.0), (DO_CHANGE_SPEED, None, None, 0.0, (2, 0.5)),
                           (WP, 20.0, 20.0, 9.0)))
    flight = fly(rig, 90.0, until_reached=6)
    starts = [flight.first(f"Mission: {seq} WP").t for seq in (2, 4, 6)]
    cruise1 = [speed(s) for s in between(flight, starts[0] + 3.0, starts[1] - 1.0)]
    cruise2 = [speed(s) for s in between(flight, starts[1] + 3.0, starts[2] - 1.0)]
    climb = between(flight, starts[2], flight.samples[-1].t)
    assert max(cruise1) < 3.0 and min(cruise1) > 2.6                    # WPNAV_SPEED 3 m/s (the loop's lag)
    assert max(cruise2) < 1.5 and sum(cruise2) / len(cruise2) == pytest.approx(sum(cruise1) / len(cruise1) / 2,
                                                                             rel=0.03)   # DO_CHANGE_SPEED 1.5
    assert max(s.f[5] for s in climb) < 0.5 + 0.15                      # ... and 0.5 m/s climb (WPNAV_SPEED_UP 1.5)
    mid = [s.f[5] for s in climb if 6.0 < s.f[2] < 8.0]
    assert sum(mid) / len(mid) == pytest.approx(0.5, abs=0.05)
    assert {3, 5} <= set(flight.reached_seqs)                           # do commands are reported done too


def test_condition_delay_holds_the_do_command_after_it_not_the_leg():
    rig = auto_rig(mission(takeoff(5.0), (CONDITION_DELAY, None, None, 0.0, (3,)),
                           (DO_CHANGE_SPEED, None, None, 0.0, (1, 1.0)), (WP, 40.0, 0.0, 5.0)))
    flight = fly(rig, 40.0, until=lambda s: s.f[0] > 30.0)
    t0 = flight.first("Mission: 4 WP").t
    assert flight.first("Mission: 2 CondDelay").t == t0                  # the leg starts with the delay
    t_speed = flight.first("Mission: 3 ChangeSpeed").t
    assert 3.0 < t_speed - t0 <= 3.0 + 2 * TICK
    assert [e.t for e in flight.reached if e.what == 2] == [pytest.approx(t_speed - TICK)]
    assert max(speed(s) for s in between(flight, t0, t_speed)) > 2.5    # flying meanwhile, at WPNAV_SPEED
    assert max(speed(s) for s in between(flight, t_speed + 3.0, flight.samples[-1].t)) < 1.1


@pytest.mark.parametrize(("yaw_param", "final_deg", "passes_deg"), [
    ((90, 0, 1, 0), -90.0, None),          # compass 90 (east), clockwise: NWU yaw -90
    ((270, 0, 1, 0), 90.0, -90.0),         # compass 270 (west) the long way round, clockwise: through east
    ((45, 20, -1, 1), 45.0, None),         # 45 counter-clockwise of the heading, at 20 deg/s
])
def test_condition_yaw_turns_to_its_heading_in_its_direction_at_its_rate(yaw_param, final_deg, passes_deg):
    rig = auto_rig(mission(takeoff(5.0), (CONDITION_YAW, None, None, 0.0, yaw_param), (NAV_LOITER_UNLIM, 0.0, 0.0,
                                                                                     5.0)))
    flight = fly(rig, 25.0)
    (event,) = [e for e in flight.reached if e.what == 2]
    assert abs(math.degrees(math.remainder(event.f[8] - math.radians(final_deg), math.tau))) <= 2.1
    assert abs(math.degrees(math.remainder(flight.samples[-1].f[8] - math.radians(final_deg), math.tau))) < 1.0
    rate = max(abs(s.f[11]) for s in flight.samples)
    assert math.degrees(rate) < (yaw_param[1] or 60.0) * 1.25           # ATC_SLEW_YAW's 60 deg/s, or param2
    turn = abs(math.remainder(math.radians(yaw_param[0]), math.tau)) if yaw_param[3] else None
    if turn is not None:
        assert event.t - flight.first("Mission: 2 CondYaw").t > turn / math.radians(yaw_param[1])
    if passes_deg is not None:
        assert any(abs(math.degrees(math.remainder(s.f[8] - math.radians(passes_deg), math.tau))) < 3
                   for s in flight.samples)


def test_do_set_roi_points_the_nose_at_the_location_on_the_legs_after_it():
    roi = (5.0, 20.0)
    rig = auto_rig(mission(takeoff(5.0), (DO_SET_ROI, *roi, 5.0), (WP, 15.0, 0.0, 5.0), (WP, 15.0, -10.0, 5.0)))
    flight = fly(rig, 40.0, until_reached=4)
    later = between(flight, flight.first("Mission: 2 SetROI").t + 4.0, flight.samples[-1].t)
    assert later
    for s in later:
        bearing = math.atan2(roi[1] - s.f[1], roi[0] - s.f[0])
        assert abs(math.degrees(math.remainder(s.f[8] - bearing, math.tau))) < 6.0


@pytest.mark.parametrize("here", [True, False])
def test_do_set_home_moves_where_rtl_lands(here):
    at = (10.0, 5.0, 5.0)
    set_home = (DO_SET_HOME, None, None, 0.0, (1,)) if here else (DO_SET_HOME, -4.0, 8.0, 0.0, (0,))
    rig = auto_rig(mission(takeoff(5.0), (WP, *at), set_home, (WP, 0.0, 0.0, 5.0), (NAV_RETURN_TO_LAUNCH,)))
    flight = fly(rig, 120.0, until=disarmed)
    home = rig.ap.home_offset
    if here:
        (event,) = [e for e in flight.reached if e.what == 2]
        assert dist3(home, *at) < 2.0 + 0.05 and dist3(home, *event.f[:3]) < 0.05
    else:
        assert home == (-4.0, 8.0, 0.0)
    last = flight.samples[-1]
    assert not last.armed and math.hypot(last.f[0] - home[0], last.f[1] - home[1]) < 0.5
    assert flight.reached_seqs == [1, 2, 3, 4, 5]                        # the RTL item too, on touchdown


# --- loiters -------------------------------------------------------------------------------------------------

def test_loiter_time_holds_there_param1_seconds_then_goes_on():
    rig = auto_rig(mission(takeoff(5.0), (NAV_LOITER_TIME, 8.0, 0.0, 5.0, (4,)), (WP, 8.0, 8.0, 5.0)))
    flight = fly(rig, 40.0, until_reached=3)
    start = flight.first("Mission: 2 LoitTime").t
    arrived = next(s.t for s in flight.samples if s.t > start and dist3(s.f, 8.0, 0.0, 5.0) <= 2.0
                   and math.hypot(*s.f[3:6]) < 0.5)                     # there and stopped (0.5 m/s)
    (event,) = [e for e in flight.reached if e.what == 2]
    assert event.t - arrived == pytest.approx(4.0, abs=2 * TICK)


def test_loiter_unlimited_holds_there_for_ever():
    rig = auto_rig(mission(takeoff(5.0), (NAV_LOITER_UNLIM, 6.0, -3.0, 6.0), (WP, 0.0, 0.0, 5.0)))
    flight = fly(rig, 60.0)
    assert flight.reached_seqs == [1]
    assert all(dist3(s.f, 6.0, -3.0, 6.0) < 0.2 for s in flight.samples[-400 * 30:])


@pytest.mark.parametrize("ccw", [True, False])
def test_loiter_turns_goes_round_the_centre_param1_times_facing_it(ccw):
    centre, radius = (10.0, 0.0), 6.0
    rig = auto_rig(mission(takeoff(5.0), (NAV_LOITER_TURNS, *centre, 5.0, (2, 0, -radius if ccw else radius)),
                           (WP, 0.0, 0.0, 5.0)))
    flight = fly(rig, 90.0, until_reached=3)
    t_round = flight.first("Mission: starting circle 1/2").t
    (done,) = [e for e in flight.reached if e.what == 2]
    assert flight.first("Mission: starting circle 2/2").t < done.t
    rounds = between(flight, t_round, done.t)
    assert all(abs(math.hypot(s.f[0] - centre[0], s.f[1] - centre[1]) - radius) < 0.6 for s in rounds)
    bearings = [math.atan2(s.f[1] - centre[1], s.f[0] - centre[0]) for s in rounds]
    swept = sum(math.remainder(b - a, math.tau) for a, b in zip(bearings, bearings[1:]))
    assert swept / math.tau == pytest.approx(2.0 if ccw else -2.0, abs=0.1)   # NWU: counter-clockwise is +
    omega = math.radians(20.0)                                            # CIRCLE_RATE (1.7 m/s along it)
    assert done.t - t_round == pytest.approx(2 * math.tau / omega, rel=0.05)
    facing = [abs(math.remainder(s.f[8] - math.atan2(centre[1] - s.f[1], centre[0] - s.f[0]), math.tau))
              for s in rounds[len(rounds) // 4:]]
    assert max(facing) < math.radians(10.0)


# --- the end of a mission, and what AUTO refuses ---------------------------------------------------------------

def test_after_the_last_item_it_holds_there_in_auto():
    rig = auto_rig(mission(takeoff(5.0), (WP, 10.0, 0.0, 5.0)))
    flight = fly(rig, 40.0)
    done = flight.first("Mission complete")
    assert [e.t for e in flight.reached if e.what == 2] == [done.t]
    assert rig.ap.mode == Mode.AUTO and rig.ap.armed
    assert all(dist3(s.f, 10.0, 0.0, 5.0) < 0.3 for s in between(flight, done.t + 8.0, flight.samples[-1].t))
    assert rig.ap.status().mission_seq == 2


@pytest.mark.parametrize("plan", [(), (HOME,)], ids=["none", "home only"])
def test_auto_without_a_mission_is_refused_and_the_mode_stays(plan):
    rig = Rig(AUTO_OPTIONS=1)
    rig.tick()
    rig.ap.set_plan(MISSION, plan)
    assert rig.ap.set_mode(Mode.AUTO) == Result("failed", "Mode change to AUTO failed: init failed")
    assert rig.ap.mode == Mode.STABILIZE
    assert (4, "Mode change to AUTO failed: init failed") in rig.ap.drain_messages()
    assert rig.ap.start_mission().result == "failed" and rig.ap.mode == Mode.STABILIZE


@pytest.mark.parametrize(("options", "armable"), [(0, False), (1, True), (2, False), (7, True)])
def test_arming_in_auto_needs_auto_options_bit_0(options, armable):
    rig = Rig(AUTO_OPTIONS=options)
    rig.tick()
    rig.ap.set_plan(MISSION, mission(takeoff(5.0), (WP, 5.0, 0.0, 5.0)))
    assert rig.ap.set_mode(Mode.AUTO) == ACCEPTED                       # disarmed: enters, waits at the takeoff
    result = rig.ap.arm()
    assert result == (ACCEPTED if armable else Result("failed", "Arm: mode AUTO not armable"))
    fly(rig, 6.0)
    assert (rig.f[2] > 4.5) == armable                                  # armed in AUTO: the takeoff goes


def test_auto_armed_on_the_ground_needs_a_mission_that_starts_with_a_takeoff():
    rig = Rig()
    rig.tick()
    assert rig.ap.set_mode(Mode.GUIDED) == ACCEPTED and rig.ap.arm() == ACCEPTED
    rig.ap.set_plan(MISSION, mission((WP, 5.0, 0.0, 5.0)))
    rig.ap.drain_messages()
    assert rig.ap.set_mode(Mode.AUTO).result == "failed" and rig.ap.mode == Mode.GUIDED
    assert rig.ap.drain_messages() == [(2, "Auto: Missing Takeoff Cmd"), (4, "Mode change to AUTO failed: init failed")]
    rig.ap.set_plan(MISSION, mission(takeoff(4.0), (WP, 5.0, 0.0, 5.0)))
    assert rig.ap.set_mode(Mode.AUTO) == ACCEPTED
    flight = fly(rig, 12.0)
    assert flight.reached_seqs[:2] == [1, 2]


def test_mission_start_from_guided_on_the_ground_takes_off_and_restarts_a_completed_mission():
    rig = Rig()
    rig.tick()
    assert rig.ap.set_mode(Mode.GUIDED) == ACCEPTED and rig.ap.arm() == ACCEPTED
    rig.ap.set_plan(MISSION, mission(takeoff(5.0), (WP, 6.0, 0.0, 5.0)))
    assert rig.ap.start_mission(2, 0).result == "denied" and rig.ap.mode == Mode.GUIDED   # first/last: not supported
    assert rig.ap.start_mission() == ACCEPTED and rig.ap.mode == Mode.AUTO
    flight = fly(rig, 30.0)
    assert flight.reached_seqs == [1, 2] and flight.first("Mission complete")
    assert rig.ap.start_mission() == ACCEPTED                           # complete: from the first item again
    again = fly(rig, 10.0)
    assert again.reached_seqs == [1, 2] and again.first("Mission: 1 Takeoff")


def test_rtl_item_returns_lands_and_disarms_the_mission_reset_after():
    rig = auto_rig(mission(takeoff(5.0), (WP, 10.0, 0.0, 5.0), (NAV_RETURN_TO_LAUNCH,)), RTL_ALT=800)
    flight = fly(rig, 90.0, until=disarmed)
    assert flight.reached_seqs == [1, 2, 3]
    assert max(s.f[2] for s in flight.samples) > 7.5                    # RTL_ALT 8 m first
    last = flight.samples[-1]
    assert math.hypot(last.f[0], last.f[1]) < 0.5 and not last.armed
    assert rig.ap.status().mission_seq == 1                             # reset on disarming, item 1 next


# --- changing the mission or the current item in flight -------------------------------------------------------

def test_a_new_mission_while_flying_a_leg_restarts_that_item_from_the_new_plan():
    rig = auto_rig(mission(takeoff(5.0), (WP, 30.0, 0.0, 5.0), (WP, 0.0, 0.0, 5.0)))
    fly(rig, 7.0)
    assert rig.ap.status().mission_seq == 2 and 2.0 < rig.f[0] < 20.0
    rig.ap.set_plan(MISSION, mission(takeoff(5.0), (WP, 0.0, 20.0, 5.0), (WP, 0.0, 0.0, 5.0)))
    flight = fly(rig, 40.0, until_reached=2)
    assert [e.what for e in flight.texts[:2]] == ["Mission: 2 WP", "Auto mission changed, restarted command"]
    assert dist3(flight.reached[-1].f, 0.0, 20.0, 5.0) <= 2.02


def test_a_new_mission_without_the_item_in_force_leaves_the_leg_flying_and_ends():
    rig = auto_rig(mission(takeoff(5.0), (WP, 0.0, 0.0, 5.0), (WP, 20.0, 0.0, 5.0), (WP, 0.0, 0.0, 5.0)))
    fly(rig, 8.0)
    assert rig.ap.status().mission_seq == 3
    rig.ap.set_plan(MISSION, mission(takeoff(5.0)))
    flight = fly(rig, 20.0)
    assert flight.texts[0].what == "Auto mission changed but failed to restart command"
    assert dist3(flight.reached[0].f, 20.0, 0.0, 5.0) <= 2.02 and flight.first("Mission complete")


def test_set_mission_current_flies_that_item_next():
    rig = auto_rig(mission(takeoff(5.0), (WP, 30.0, 0.0, 5.0), (WP, 30.0, 30.0, 5.0), (WP, 0.0, 8.0, 5.0)))
    fly(rig, 6.0)
    assert rig.ap.set_mission_current(4) == ACCEPTED
    flight = fly(rig, 30.0, until_reached=4)
    assert flight.reached_seqs == [4] and flight.first("Mission: 4 WP").t == flight.samples[0].t
    assert dist3(flight.reached[0].f, 0.0, 8.0, 5.0) <= 2.02
    assert rig.ap.set_mission_current(9).result == "failed"


def test_a_waypoint_without_a_position_is_where_the_last_leg_ended():
    rig = auto_rig(mission(takeoff(5.0), (WP, 8.0, 4.0, 5.0), (WP, None, None, 9.0), (NAV_LOITER_UNLIM, None, None)))
    flight = fly(rig, 30.0)
    assert flight.reached_seqs == [1, 2, 3]
    assert dist3(flight.samples[-1].f, 8.0, 4.0, 9.0) < 0.2              # straight up from item 2, held there


def test_a_scripted_reference_flight_keeps_no_plan_and_refuses_auto_and_the_mission_commands():
    scripted = ScriptedFlight(FlightCore(build_law(ControllerChoice(), load_fc_airframe()), 400.0))
    scripted.set_plan(MISSION, mission(takeoff(5.0), (WP, 5.0, 0.0, 5.0)))
    refusal = Result("denied", ScriptedFlight.REFUSAL)
    assert scripted.set_mode(Mode.AUTO) == refusal and scripted.start_mission() == refusal
    assert scripted.set_mission_current(1) == refusal and scripted.fence_enable(True) == refusal
    assert scripted.drain_reached() == [] and scripted.status().mission_seq == 0 and scripted.status().fence is None


def test_disarming_outside_auto_resets_the_mission_to_its_start():
    rig = auto_rig(mission(takeoff(5.0), (WP, 6.0, 0.0, 5.0), (WP, 6.0, 6.0, 5.0), (WP, 0.0, 6.0, 5.0)))
    fly(rig, 30.0, until_reached=2)
    assert rig.ap.set_mode(Mode.LAND) == ACCEPTED and rig.ap.status().mission_seq == 3   # stopped at item 3
    fly(rig, 40.0, until=disarmed)
    assert rig.ap.status().mission_seq == 0                             # reset on disarming, as ArduCopter
    assert rig.ap.set_mode(Mode.AUTO) == ACCEPTED                       # MIS_RESTART 0, yet from the start
    assert rig.ap.status().mission_seq == 1


# --- WP_YAW_BEHAVIOR --------------------------------------------------------------------------------------------

def _deg_off(yaw: float, want: float) -> float:
    return abs(math.degrees(math.remainder(yaw - want, math.tau)))


@pytest.mark.parametrize("behavior", [0, 1, 2, 3])
def test_wp_yaw_behavior_points_the_nose_on_auto_legs(behavior):
    """0 holds the heading, 1 and 2 face the next waypoint (held within 2 m of it), 3 looks along the ground course
    above 1 m/s. The second leg flies west (NWU yaw +90 degrees), the takeoff held the heading (0)."""
    rig = auto_rig(mission(takeoff(5.0), (WP, 20.0, 0.0, 5.0), (WP, 20.0, 25.0, 5.0)), WP_YAW_BEHAVIOR=behavior)
    flight = fly(rig, 60.0, until_reached=3)
    assert flight.reached_seqs == [1, 2, 3]
    t_leg = flight.first("Mission: 3 WP").t
    takeoff_yaws = [s.f[8] for s in flight.samples if s.t < flight.first("Mission: 2 WP").t]
    assert max(abs(y) for y in takeoff_yaws) < 1e-3                     # the takeoff holds the heading
    leg = [s for s in between(flight, t_leg + 3.0, flight.samples[-1].t) if abs(s.f[1] - 25.0) > 2.5]
    assert len(leg) > 400
    for s in leg:
        if behavior == 0:
            assert _deg_off(s.f[8], 0.0) < 1.0
        elif behavior in (1, 2):
            assert _deg_off(s.f[8], math.atan2(25.0 - s.f[1], 20.0 - s.f[0])) < 5.0
        elif speed(s) > 2.0:
            assert _deg_off(s.f[8], math.atan2(s.f[4], s.f[3])) < 10.0
    if behavior == 3:
        assert any(_deg_off(s.f[8], math.pi / 2) < 10.0 for s in leg)


@pytest.mark.parametrize("behavior", [0, 1, 2, 3])
def test_wp_yaw_behavior_in_rtl_faces_home_only_for_1_and_3_then_lands_on_the_armed_heading(behavior):
    rig = Rig(WP_YAW_BEHAVIOR=behavior, RTL_ALT=800)
    rig.take_off(5.0, 6.0)
    assert rig.ap.set_position_target(20.0, 20.0, 5.0) == ACCEPTED    # GUIDED keeps the heading: 0
    fly(rig, 15.0)
    assert rig.ap.set_mode(Mode.RTL) == ACCEPTED
    flight = fly(rig, 80.0, until=disarmed)
    t_return, t_land = flight.first("RTL: returning home").t, flight.first("RTL: landing").t
    climb = [s for s in flight.samples if s.t < t_return]
    assert max(_deg_off(s.f[8], 0.0) for s in climb) < 1.0                # the climb holds the heading
    back = [s for s in between(flight, t_return + 4.0, t_land) if math.hypot(s.f[0], s.f[1]) > 3.0]
    assert back
    home_bearing = math.atan2(-20.0, -20.0)                             # -135 degrees
    for s in back:
        want = home_bearing if behavior in (1, 3) else 0.0
        assert _deg_off(s.f[8], want) < 8.0, (behavior, math.degrees(s.f[8]))
    assert _deg_off(flight.samples[-1].f[8], 0.0) < 2.0                  # landed on the heading it was armed at


@pytest.mark.parametrize("behavior", [1, 3])
def test_wp_yaw_behavior_3_follows_the_course_where_1_already_faces_the_next_waypoint(behavior):
    """Flying through a waypoint and back: still moving north after it, 1 turns the nose to the next waypoint at
    once, 3 keeps it on the course (north) until the vehicle moves south."""
    rig = auto_rig(mission(takeoff(5.0), (WP, 25.0, 0.0, 5.0), (WP, 0.0, 3.0, 5.0)), WP_YAW_BEHAVIOR=behavior)
    flight = fly(rig, 60.0, until_reached=3)
    t_back = flight.first("Mission: 3 WP").t
    still_north = [s for s in flight.samples if s.t > t_back and s.f[3] > 1.0]
    going_south = [s for s in flight.samples if s.t > t_back + 4.0 and s.f[3] < -2.0]
    assert len(still_north) > 40 and going_south
    turned = max(abs(math.degrees(s.f[8])) for s in still_north)
    assert (turned < 8.0) if behavior == 3 else (turned > 15.0), turned
    assert min(abs(math.degrees(s.f[8])) for s in going_south) > 165.0      # both face south in the end


# --- NAV_SPLINE_WAYPOINT ------------------------------------------------------------------------------------

def _off_the_legs(p: tuple[float, ...], corners: list[tuple[float, float]]) -> float:
    """How far ``p`` is from the straight legs joining ``corners`` in turn [m]."""
    out = math.inf
    for (ax, ay), (bx, by) in zip(corners, corners[1:]):
        dx, dy = bx - ax, by - ay
        t = min(1.0, max(0.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / (dx * dx + dy * dy)))
        out = min(out, math.hypot(p[0] - ax - t * dx, p[1] - ay - t * dy))
    return out


@pytest.mark.parametrize("command", [WP, NAV_SPLINE_WAYPOINT])
def test_spline_waypoints_fly_a_curve_through_each_point_where_waypoints_fly_straight_legs(command):
    corners = [(0.0, 0.0), (20.0, 0.0), (20.0, 20.0), (0.0, 20.0), (0.0, 0.0)]
    rig = auto_rig(mission(takeoff(5.0), (WP, 0.0, 0.0, 5.0), *[(command, x, y, 5.0) for x, y in corners[1:4]],
                           (WP, 0.0, 0.0, 5.0)))
    flight = fly(rig, 120.0, until_reached=6)
    assert flight.reached_seqs == [1, 2, 3, 4, 5, 6]
    for event in flight.reached[2:5]:                                   # through each point, flying on
        assert dist3(event.f, *corners[event.what - 2], 5.0) <= 2.0 + 0.02 and speed(event) > 1.5
    after = [s for s in flight.samples if s.t > flight.reached[1].t]
    off = max(_off_the_legs(s.f, corners) for s in after)
    if command == NAV_SPLINE_WAYPOINT:
        assert off > 3.0, off                                           # a curve round the corners
    else:
        assert off < 1.0, off                                           # straight legs


def test_a_spline_waypoint_with_nothing_after_it_ends_in_a_stop_there():
    rig = auto_rig(mission(takeoff(5.0), (NAV_SPLINE_WAYPOINT, 15.0, 10.0, 5.0)))
    flight = fly(rig, 60.0, until=lambda s: flight_done(rig))
    assert [e.what for e in flight.reached] == [1, 2]
    assert dist3(flight.reached[1].f, 15.0, 10.0, 5.0) < 2.0 and speed(flight.reached[1]) < 0.5
    assert flight.first("Mission complete")


def flight_done(rig) -> bool:
    return rig.ap.mission.state == "complete"
