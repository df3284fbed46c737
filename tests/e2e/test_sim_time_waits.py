"""Waits in simulated time (hexlink.gcs.client.Vehicle.wait_*), flown through the sitl fixture of hexlink's pytest
plugin: the vehicle's telemetry carries the simulator's clock, a wait's timeout counts simulated seconds at any
speed-up, and a dead simulator ends a wait at once.

Instances: chosen by the fixture (230 up); none fixed.
"""

from __future__ import annotations

import pytest

from hexlink.gcs.client import ClientError

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("speedup", [0.0, 10.0])
def test_a_sim_time_timeout_counts_simulated_seconds_at_any_speedup(sitl, speedup):
    run = sitl(speedup=speedup)
    v = run.vehicle
    t0 = v.sim_time_s
    assert t0 > 0
    reached = v.wait_sim(2.0)
    waited_ms = round((reached - t0) * 1000)            # in the telemetry's ms: 2.03 - 0.03 is 1.9999999999999998 s
    assert 2000 <= waited_ms < 3000                     # 50 Hz of stamped telemetry: steps of about F / 50 s
    start = v.sim_time_s
    with pytest.raises(ClientError, match="timed out after 3 simulated s") as exc:
        v.wait_sim_until(lambda v: False, timeout=3.0, what="nothing")
    waited = v.sim_time_s - start
    assert 3.0 < waited < 4.0, exc.value
    # The vehicle's time is the simulator's: never ahead of the simulator's own clock at its end.
    last_seen = v.sim_time_s
    flight = run.stop()
    assert last_seen <= flight.summary["sim"]["sim_time_s"] + 1e-9
    assert flight.summary["speedup"] == speedup


def test_a_flight_with_sim_time_waits_at_speedup_10(sitl):
    run = sitl(speedup=10, controller="smc")
    v = run.vehicle
    assert v.set_mode("GUIDED") == 0
    assert v.wait_mode("GUIDED", timeout=5) == "GUIDED"
    assert v.arm() == 0
    v.wait_armed(timeout=5)
    assert v.takeoff(5) == 0
    took_off = v.sim_time_s
    alt = v.wait_altitude(5, within=0.15, timeout=20)
    assert abs(alt - 5) <= 0.15
    assert v.sim_time_s - took_off > 2.0                # the climb takes simulated time (1.5 m/s), whatever the pace
    assert v.set_mode("LAND") == 0
    v.wait_landed(timeout=40)
    v.wait_disarmed(timeout=10)
    assert not v.armed and v.altitude_m < 0.3
    with pytest.raises(ClientError, match="timed out after 0.5 simulated s"):
        v.wait_altitude(50, within=0.1, timeout=0.5)    # an altitude it never reaches


def test_a_dead_simulator_ends_a_wait_at_once_and_the_backstop_bounds_a_stopped_clock(sitl):
    run = sitl(speedup=1)
    v = run.vehicle
    with pytest.raises(ClientError, match="wall-clock backstop"):
        v.wait_sim_until(lambda v: False, timeout=None, what="nothing", wall_timeout_s=0.5)
    run.pair.children["sim"].proc.kill()
    with pytest.raises(ClientError, match="is down: the simulator"):
        v.wait_sim(600)
    run.stop()


def test_every_instance_of_two_pairs_in_one_test_differs_and_both_fly(sitl):
    a, b = sitl(speedup=0), sitl(speedup=0, controller="pid", gcs_faults="loss=0.05")
    assert a.instance != b.instance
    ta, tb = a.vehicle.wait_sim(1.0), b.vehicle.wait_sim(1.0)
    assert ta > 0 and tb > 0
    stats = b.link_stats
    assert "gcs_relay" in stats and stats["gcs_relay"]["forward"]["packets"] > 0
    assert b.summary["controller"] == "pid" and a.summary["controller"] == "smc"
