"""The waypoint mission flown in-process (`mission = "waypoints"`): its cross-track metric, its judge and its row
through the campaign runner."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hexlink.campaign.runner import run_campaign
from hexlink.campaign.spec import from_dict
from hexlink.campaign.table import read_results
from hexlink.flight.metrics import cross_track, cross_track_stats
from hexlink.flight.mission import MISSIONS, SQUARE_M, Sensors, fly_cell, fly_seconds, fly_waypoints, square_plan
from hexlink.flight.sensor_link import sensor_deliveries
from hexlink.link.faults import FaultSpec, parse_faults


def test_cross_track_is_the_distance_from_the_legs_line():
    points = np.array([[0.0, 1.0], [5.0, -2.0], [12.0, 0.5], [-3.0, 4.0]])
    # the leg along x from (0, 0) to (10, 0): the |y| of each point, beyond the ends too (a line, not a segment)
    assert cross_track(points, (0.0, 0.0), (10.0, 0.0)) == pytest.approx([1.0, 2.0, 0.5, 4.0])
    # a diagonal leg: (1, 1) lies on it, (0, 2) is sqrt(2) off
    assert cross_track([[1.0, 1.0], [0.0, 2.0]], (0.0, 0.0), (3.0, 3.0)) == pytest.approx([0.0, math.sqrt(2.0)])
    # trimmed: only the points more than 2 m along from either end of the 10 m leg
    assert cross_track(points, (0.0, 0.0), (10.0, 0.0), trim_m=2.0) == pytest.approx([2.0])
    # a leg of no length measures from its point
    assert cross_track([[3.0, 4.0]], (0.0, 0.0), (0.0, 0.0)) == pytest.approx([5.0])


def test_cross_track_stats_are_over_every_sample_of_every_leg():
    legs = [(np.array([[0.0, 1.0], [1.0, 1.0]]), (0.0, 0.0), (5.0, 0.0)),
            (np.array([[5.0, 3.0]]), (5.0, 0.0), (5.0, 5.0)),
            (np.empty((0, 2)), (5.0, 5.0), (0.0, 5.0))]
    rms, worst = cross_track_stats(legs)
    assert rms == pytest.approx(math.sqrt((1 + 1 + 0) / 3)) and worst == pytest.approx(1.0)
    assert all(math.isnan(v) for v in cross_track_stats([]))


def test_the_square_plan_is_home_takeoff_four_corners_and_land():
    plan = square_plan()
    assert [it.seq for it in plan] == list(range(len(plan)))
    corners = [(it.x, it.y) for it in plan[2:6]]
    assert corners == [(SQUARE_M, 0.0), (SQUARE_M, SQUARE_M), (0.0, SQUARE_M), (0.0, 0.0)]


def test_a_clean_link_flies_every_waypoint_in_order_close_to_its_legs():
    row = fly_waypoints("smc", 0.0, 0.0, 0)
    assert row["success"] and row["landed"] and row["reached"] == 5
    times = [row[f"wp{seq}_s"] for seq in range(1, 6)]
    assert times == sorted(times) and row["mission_s"] > times[-1]
    assert row["xtrack_rms_m"] < 0.3 and row["xtrack_max_m"] < 0.8 and not row["crashed"]
    assert row["leg_alt_max_error_m"] < 0.2 and 0.2 < row["touchdown_speed_mps"] < 1.0   # LAND descends at 0.5 m/s


def test_a_bad_link_costs_cross_track_error_and_can_lose_the_mission():
    clean, bad = fly_waypoints("smc", 0.0, 0.0, 0), fly_waypoints("smc", 0.3, 50.0, 0)
    assert bad["xtrack_rms_m"] > 5 * clean["xtrack_rms_m"]
    assert not bad["success"] and bad["reached"] < clean["reached"]
    assert bad["wp5_s"] is None and bad["mission_s"] is None     # never reached, never finished: no time
    assert bad["crashed"]


def test_the_campaign_flies_the_waypoint_mission_as_fly_waypoints_does(tmp_path):
    spec = from_dict({"name": "wp", "engine": "auto", "base": {"mission": "waypoints", "seed": 2},
                      "grid": {"controller": ["pid"], "loss": [0.1], "link_delay_ms": [10.0]}})
    rows = read_results(run_campaign(spec, tmp_path, workers=1, progress=False).results)
    assert len(rows) == 1 and rows[0]["error"] is None
    direct = fly_waypoints("pid", 0.1, 10.0, 2)
    for k, v in direct.items():
        assert rows[0][k] == v, k
    with pytest.raises(Exception, match="expected one of"):
        from_dict({"name": "x", "base": {"mission": "figure-eight"}})
    assert set(MISSIONS) == {"takeoff-hold-land", "waypoints"}


def test_on_its_estimator_the_autopilot_takes_off_holds_and_lands_a_little_worse_than_on_the_truth():
    truth, raw = fly_cell("smc", 0.0, 0.0, 0), fly_cell("smc", 0.0, 0.0, 0, Sensors())
    assert raw["success"] and raw["landed"]
    assert 0.0 < raw["estimate_z_error_max_m"] < 1.0                   # the barometer's and the GPS's errors
    assert raw["hold_iae"] > 10 * truth["hold_iae"]                     # what the estimate costs the hold
    assert "estimate_z_error_max_m" not in truth
    noisy = fly_cell("smc", 0.0, 0.0, 0, Sensors(imu_noise_x=10.0))
    assert noisy["hold_iae"] != raw["hold_iae"]                         # the IMU's noise reaches the flight


def test_a_gps_lost_in_the_hold_sets_off_the_ekf_failsafe_and_the_vehicle_still_lands():
    row = fly_cell("pid", 0.0, 0.0, 0, Sensors(faults="gps_lost@28"))
    assert row["ekf_failsafe"] and row["landed"]
    assert not fly_cell("pid", 0.0, 0.0, 0, Sensors())["ekf_failsafe"]


def test_a_clean_link_flies_as_the_fault_model_with_no_faults_would(monkeypatch):
    """A clean link delivers every frame and answer at once, without the fault model: the same flight to the last
    digit as through the model."""
    shortcut = fly_cell("smc", 0.0, 0.0, 0), fly_waypoints("pid", 0.0, 0.0, 0)
    monkeypatch.setattr(FaultSpec, "empty", property(lambda self: False))
    assert (fly_cell("smc", 0.0, 0.0, 0), fly_waypoints("pid", 0.0, 0.0, 0)) == shortcut


def test_a_clean_links_frames_arrive_when_sent_as_the_fault_model_says(monkeypatch):
    spec = parse_faults("loss=0,delay=0ms,seed=4")
    shortcut = sensor_deliveries(spec, 4000, 400.0)
    monkeypatch.setattr(FaultSpec, "empty", property(lambda self: False))
    assert spec.empty is False and shortcut.tobytes() == sensor_deliveries(spec, 4000, 400.0).tobytes()


def test_fly_seconds_flies_exactly_that_long_past_the_pilots_end_and_on_the_estimator():
    assert fly_seconds("smc", 35.0) == 14000          # the cell lands and disarms before 35 s: the rest on the ground
    assert fly_seconds("pid", 0.5, Sensors()) == 200


def test_raw_sensor_inputs_are_checked_before_any_flight():
    with pytest.raises(Exception, match="need sensors = 'raw'"):
        from_dict({"name": "x", "base": {"mission": "takeoff-hold-land", "imu_noise_x": 3.0}})
    with pytest.raises(Exception, match="expected 'state' or 'raw'"):
        from_dict({"name": "x", "base": {"mission": "takeoff-hold-land", "sensors": "perfect"}})
    with pytest.raises(Exception, match="sensor"):
        from_dict({"name": "x", "base": {"mission": "takeoff-hold-land", "sensors": "raw", "sensor_faults": "gps@1"}})
    with pytest.raises(ValueError, match="clean link"):
        fly_cell("pid", 0.1, 0.0, 0, Sensors())
