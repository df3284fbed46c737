"""Rally points (firmware_model.rally, RTL's destination): ArduCopter's choice between home and the nearest rally
point (RALLY_LIMIT_KM, RALLY_INCL_HOME), flown in-process with the Rig, for RTL and for a failsafe that RTLs."""

from __future__ import annotations

import math

import pytest

from firmware_model.interface import Mode
from firmware_model.mission.items import RALLY, RALLY_POINT
from firmware_model.rally import rtl_destination
from tests.firmware_model.plan_rig import ACCEPTED, disarmed, fly, item
from tests.firmware_model.test_autopilot import Rig

HOME = (0.0, 0.0, 0.0)


@pytest.mark.parametrize(("points", "limit_km", "incl_home", "expected"), [
    ((), 0.3, True, (HOME, False)),                                    # none: home
    (((10, 3, 12), (-4, 0, 10)), 0.3, True, ((10, 3, 12), True)),      # the nearest, nearer than home
    (((20, 0, 5),), 0.3, True, (HOME, False)),                         # home nearer, and it counts
    (((20, 0, 5),), 0.3, False, ((20, 0, 5), True)),                   # home does not count
    (((20, 0, 5),), 0.01, False, (HOME, False)),                       # beyond RALLY_LIMIT_KM (10 m): home
    (((20, 0, 5),), 0.0, False, ((20, 0, 5), True)),                   # 0: no limit
])
def test_the_choice_between_home_and_the_nearest_rally_point(points, limit_km, incl_home, expected):
    assert rtl_destination(points, 8.0, 0.0, HOME, limit_km, incl_home) == expected


def rally_rig(points: tuple[tuple[float, float, float], ...], at: tuple[float, float], **params: float) -> Rig:
    """Flying in GUIDED, holding at ``at`` (5 m up), with these rally points."""
    rig = Rig(RTL_ALT=800, **params)
    rig.tick()
    rig.ap.set_plan(RALLY, tuple(item(k, RALLY_POINT, *p) for k, p in enumerate(points)))
    rig.take_off(5.0, 5.0)
    assert rig.ap.set_position_target(*at, 5.0) == ACCEPTED
    rig.run(2.0 + math.hypot(*at) / 2.5)
    return rig


def land_spot(rig: Rig):
    flight = fly(rig, 90.0, until=disarmed)
    last = flight.samples[-1]
    assert not last.armed
    return flight, last.f[:2]


def test_rtl_goes_to_a_rally_point_nearer_than_home_at_least_at_its_altitude_and_lands_there():
    rig = rally_rig(((25.0, 10.0, 12.0), (-40.0, 0.0, 10.0)), (30.0, 0.0))
    assert rig.ap.set_mode(Mode.RTL) == ACCEPTED
    flight, spot = land_spot(rig)
    assert math.dist(spot, (25.0, 10.0)) < 0.5
    assert max(s.f[2] for s in flight.samples) == pytest.approx(12.0, abs=0.3)   # the point's 12 m over RTL_ALT 8
    assert flight.first("RTL: landing")


def test_rtl_goes_home_when_home_is_nearer_than_every_rally_point():
    rig = rally_rig(((20.0, 0.0, 5.0),), (8.0, 0.0))
    assert rig.ap.set_mode(Mode.RTL) == ACCEPTED
    _, spot = land_spot(rig)
    assert math.hypot(*spot) < 0.5


def test_without_rally_incl_home_the_nearest_rally_point_even_farther_than_home():
    rig = rally_rig(((20.0, 0.0, 5.0),), (8.0, 0.0), RALLY_INCL_HOME=0)
    assert rig.ap.set_mode(Mode.RTL) == ACCEPTED
    _, spot = land_spot(rig)
    assert math.dist(spot, (20.0, 0.0)) < 0.5


def test_a_rally_point_beyond_rally_limit_km_is_passed_over_for_home():
    rig = rally_rig(((20.0, 0.0, 5.0),), (8.0, 0.0), RALLY_INCL_HOME=0, RALLY_LIMIT_KM=0.01)
    assert rig.ap.set_mode(Mode.RTL) == ACCEPTED
    _, spot = land_spot(rig)
    assert math.hypot(*spot) < 0.5


def test_a_failsafe_that_returns_goes_to_the_rally_point_too():
    rig = rally_rig(((25.0, 10.0, 8.0),), (30.0, 0.0), FS_GCS_ENABLE=1)
    rig.ap.gcs_lost()                                                   # FS_GCS_ENABLE 1: RTL
    assert rig.ap.mode == Mode.RTL
    _, spot = land_spot(rig)
    assert math.dist(spot, (25.0, 10.0)) < 0.5
