"""Flying by hand over real MAVLink: MAVProxy's `rc` commands typed at its console, pymavlink's MANUAL_CONTROL (as
QGroundControl's joystick sends it), the arming check with the throttle up, and the RC failsafe when the
GCS-link fault relay drops the overrides. Lockstep at real time (the sticks are sent on the wall clock, as a
ground station does). Instances: free ones, chosen by the fixtures; every wait bounded, in simulated time where
it is the vehicle's."""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from hexlink.gcs.client import Vehicle
from tests.e2e.conftest import gcs_tcp

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))
from fly_mavproxy import Console  # noqa: E402  (the tool's MAVProxy-on-a-pipe, with bounded waits)

ACCEPTED, FAILED = 0, 4
RC_BIT = mavutil.mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
ON_GROUND, IN_AIR = 1, 2


def _ready(v: Vehicle) -> None:
    v.wait(lambda v: v.prearm_ok and "GLOBAL_POSITION_INT" in v.latest, 20, "pre-arm ok and a position")


def _climb_rate(v: Vehicle) -> float:
    g = v.latest.get("GLOBAL_POSITION_INT")
    return -g.vz / 100.0 if g else 0.0


def _holds(v: Vehicle, seconds: float) -> tuple[float, float]:
    """The lowest and highest altitude over ``seconds`` of simulated time."""
    lo = hi = v.altitude_m
    end = v.sim_time_s + seconds

    def watch(v):
        nonlocal lo, hi
        lo, hi = min(lo, v.altitude_m), max(hi, v.altitude_m)
        return v.sim_time_s >= end

    v.wait_sim_until(watch, seconds + 2, f"{seconds:g} s of hover")
    return lo, hi


def _said(v: Vehicle, text: str, timeout: float = 10.0) -> str:
    return v.wait_sim_until(lambda v: next((t for t in v.statustexts if text in t), None), timeout, repr(text))


@pytest.mark.slow
def test_mavproxy_rc_commands_fly_a_climb_a_hover_and_a_landing(start_pair, ground_station):
    """MAVProxy (over TCP) typed at: `rc 3 1300` and `arm throttle` in STABILIZE is refused ("Throttle too high");
    `rc 3 1000`, ALT_HOLD, armed; `rc 3 1800` climbs, `rc 3 1500` holds, `rc 3 1000` lands; DISARM_DELAY then
    disarms. A pymavlink ground station on UDP watches the altitude, the RC bit and RC_CHANNELS."""
    n = start_pair(speedup=1.0).opts.instance
    watch = ground_station(n)
    _ready(watch)
    assert watch.param_set("DISARM_DELAY", 2) == 2
    with tempfile.TemporaryDirectory(prefix="mavproxy-") as cwd:
        con = Console(gcs_tcp(n), cwd)
        try:
            con.expect(rf"online system {n + 1}", 30)
            con.send("rc 3 1300")
            con.retry("arm throttle", r"Arm: Throttle too high", 20)
            watch.wait(lambda v: v.latest.get("SYS_STATUS") and v.latest["SYS_STATUS"].onboard_control_sensors_health
                       & RC_BIT, 5, "the RC bit healthy")
            rc = watch.wait(lambda v: v.latest.get("RC_CHANNELS") if getattr(v.latest.get("RC_CHANNELS"),
                                                                              "chan3_raw", 0) == 1300 else None,
                            5, "RC_CHANNELS showing the throttle")
            assert rc.chancount == 4 and rc.chan1_raw == 1500
            assert not watch.armed
            con.send("rc 3 1000")
            con.retry("mode ALT_HOLD", r"Mode ALT_HOLD", 20)
            con.retry("arm throttle", r"\bARMED\b", 20, each_s=5.0)
            con.send("rc 3 1800")                                   # climb at 2/3 of PILOT_SPEED_UP
            watch.wait_altitude(4.0, within=0.3, timeout=15)
            assert 1.0 < _climb_rate(watch) < 2.5
            con.send("rc 3 1500")                                   # mid stick: hold
            watch.wait_sim(2.0)
            lo, hi = _holds(watch, 4.0)
            assert hi - lo < 0.15 and 3.8 < lo
            mark = len(con.text())
            con.send("rc 3 1000")                                   # full down: PILOT_SPEED_UP, then touchdown
            watch.wait_landed(timeout=20)
            watch.wait_disarmed(timeout=10)
            con.expect(r"DISARMED", 10, mark)
            assert "Disarming: landed" in watch.statustexts
            assert watch.altitude_m < 0.1
        finally:
            con.close()


def _hand_flown(v: Vehicle, climb_mps: float) -> None:
    """A pilot on MANUAL_CONTROL in STABILIZE: throttle around mid stick (the hover thrust), corrected from the
    climb rate the telemetry shows, ten times a second."""
    z = 500 + 250 * (climb_mps - _climb_rate(v))
    v.sticks_manual(z=int(min(800, max(250, z))))


def _fly_by_hand(v: Vehicle, climb, until, timeout: float, what: str) -> None:
    state = {"next": 0.0}

    def step(v):
        if time.monotonic() >= state["next"]:
            state["next"] = time.monotonic() + 0.1
            _hand_flown(v, climb(v))
        return until(v)

    v.wait_sim_until(step, timeout, what)


@pytest.mark.slow
def test_manual_control_flies_stabilize_by_hand_and_refuses_to_arm_with_the_throttle_up(start_pair, ground_station):
    n = start_pair(speedup=1.0).opts.instance
    v = ground_station(n)
    _ready(v)
    assert v.param_set("DISARM_DELAY", 2) == 2
    v.sticks_manual(z=300)
    v.pump(0.3)
    assert v.arm() == FAILED and "Arm: Throttle too high" in v.statustexts
    v.sticks_manual(z=0)
    v.pump(0.3)
    assert v.mode == "STABILIZE" and v.arm() == ACCEPTED
    _fly_by_hand(v, lambda v: 1.0, lambda v: v.altitude_m > 3.0, 15, "a hand-flown climb to 3 m")
    _fly_by_hand(v, lambda v: 0.8 * (3.5 - v.altitude_m), lambda v: v.landed_state == IN_AIR and abs(
        v.altitude_m - 3.5) < 0.15 and abs(_climb_rate(v)) < 0.1, 15, "a hand-flown hover at 3.5 m")
    lo = hi = v.altitude_m
    end = v.sim_time_s + 4.0

    def hover_until(v):
        nonlocal lo, hi
        lo, hi = min(lo, v.altitude_m), max(hi, v.altitude_m)
        return v.sim_time_s >= end

    _fly_by_hand(v, lambda v: 0.8 * (3.5 - v.altitude_m), hover_until, 6, "4 s of hover")
    assert 3.0 < lo and hi < 4.0
    _fly_by_hand(v, lambda v: -0.6, lambda v: v.landed_state == ON_GROUND, 20, "a hand-flown landing")
    v.sticks_manual(z=0)
    v.wait_disarmed(timeout=10)
    assert v.altitude_m < 0.1


@pytest.mark.slow
@pytest.mark.parametrize("fs_thr_enable, mode", [(3, "LAND"), (1, "RTL")])
def test_rc_failsafe_when_the_relay_drops_the_overrides(start_pair, ground_station, fs_thr_enable, mode):
    """The GCS-link relay passes everything but, from 20 s of its wall clock on, RC_CHANNELS_OVERRIDE (id 70):
    the heartbeat goes on (no GCS failsafe) while the sticks stop. RC_FS_TIMEOUT later: the RC failsafe, its
    STATUSTEXT, the RC bit unhealthy in SYS_STATUS, the mode FS_THR_ENABLE asks for."""
    drop_from_s = 20.0
    started = time.monotonic()                   # no later than the relay's own clock starts
    pair = start_pair(speedup=1.0, gcs_faults=f"blackout={drop_from_s:g}-600,only=70")
    v = ground_station(pair.opts.instance)
    _ready(v)
    assert v.param_set("FS_THR_ENABLE", fs_thr_enable) == fs_thr_enable
    assert v.param_set("RTL_ALT", 500) == 500
    assert v.set_mode("ALT_HOLD") == ACCEPTED
    v.sticks_rc(throttle=1000)
    v.pump(0.3)
    assert v.arm() == ACCEPTED
    v.sticks_rc(throttle=1900)
    v.wait_altitude(3.0, within=0.3, timeout=10)
    v.sticks_rc(throttle=1500)
    v.wait_sim(1.0)
    assert v.mode == "ALT_HOLD" and v.latest["SYS_STATUS"].onboard_control_sensors_health & RC_BIT
    assert time.monotonic() - started < drop_from_s - 1, "the machine was too slow to be flying before the drop"
    text = _said(v, "Radio Failsafe", timeout=drop_from_s + 10)
    assert text == ("Radio Failsafe: landing" if mode == "LAND" else "Radio Failsafe: returning home")
    v.wait_mode(mode, timeout=2)
    v.wait_sim_until(lambda v: v.latest["SYS_STATUS"].onboard_control_sensors_present & RC_BIT
                     and not v.latest["SYS_STATUS"].onboard_control_sensors_health & RC_BIT, 3,
                     "SYS_STATUS: the RC receiver unhealthy")
    assert v.heartbeat.system_status == mavutil.mavlink.MAV_STATE_CRITICAL
    v.wait_disarmed(timeout=40)                  # landed where it was, or returned home and landed
    assert not any("GCS heartbeat lost" in t for t in v.statustexts)
    v.release_sticks()
    pair.stop()
    relay = json.loads((Path(pair.opts.log_dir) / "gcs_relay_summary.json").read_text())
    back = relay["backward"]                     # ground station -> vehicle
    assert back["dropped_blackout"] > 50 and back["passed"] > 10

