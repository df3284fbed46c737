"""The pair on the raw-sensor link (``--sensors raw``), end to end: the simulator sends HIL_SENSOR and HIL_GPS, the
flight controller flies on its estimator. Until the estimator has a position a GUIDED arm is refused as
ArduCopter refuses it; EKF_STATUS_REPORT and the receiver's GPS_RAW_INT reach the ground station; the vehicle takes
off and holds on its estimate, close to the truth; the GPS lost in flight sets off the EKF failsafe, which lands.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hexlink.link.logs import STATE_COLUMNS, load_states
from hexlink.sitl.report import build_report, format_report, write_plots

# Simulated time the GPS fails: the vehicle hovers by then. At --speedup 0 each of the ground station's commands
# costs simulated seconds on a loaded machine (a fresh-clone CI run reached the hold after 22 s), so with room.
GPS_LOST_S = 34.0
Z = STATE_COLUMNS.index("z")


def test_a_raw_sensor_flight_arms_on_the_estimate_holds_on_it_and_lands_when_the_gps_is_lost(start_pair,
                                                                                           ground_station):
    pair = start_pair(speedup=0.0, sensors="raw", sensor_faults=f"gps_lost@{GPS_LOST_S:g}")
    v = ground_station(pair.opts.instance)
    v.wait_sim(1.0, wall_timeout_s=60)
    v.set_mode("GUIDED")
    assert v.arm() != 0                                          # no position yet: refused
    assert any("PreArm: EKF3 waiting for GPS" in t for t in v.statustexts), list(v.statustexts)
    v.wait_sim_until(lambda s: s.prearm_ok, 30, "the estimator's position", wall_timeout_s=120)
    v.set_message_rate("EKF_STATUS_REPORT", 50.0)                 # 1 Hz of wall clock is slow at --speedup 0
    v.wait_sim_until(lambda s: "EKF_STATUS_REPORT" in s.latest and s.latest["EKF_STATUS_REPORT"].flags & 0x18, 5,
                     "EKF_STATUS_REPORT with a position (POS_HORIZ_REL | POS_HORIZ_ABS)", wall_timeout_s=60)
    assert v.latest["EKF_STATUS_REPORT"].velocity_variance < 0.8
    gps = v.latest["GPS_RAW_INT"]
    assert gps.fix_type == 3 and gps.satellites_visible == 12 and gps.eph == 80   # the receiver's, not the state's
    assert v.arm() == 0 and v.takeoff(5.0) == 0
    v.wait_altitude(5.0, within=0.5, timeout=20, wall_timeout_s=120)
    t_hold = v.sim_time_s
    v.wait_sim(GPS_LOST_S - 1.0 - t_hold, wall_timeout_s=120)   # hovering on the estimate until the GPS goes
    v.wait_mode("LAND", timeout=15, wall_timeout_s=120)
    assert any("EKF variance" in t for t in v.statustexts), list(v.statustexts)
    v.set_message_rate("GPS_RAW_INT", 50.0)
    v.wait_sim_until(lambda s: s.latest["GPS_RAW_INT"].fix_type < 3, 3, "GPS_RAW_INT without a fix",
                     wall_timeout_s=60)                                  # the receiver's word, not the last fix
    v.wait_disarmed(timeout=40, wall_timeout_s=120)
    pair.stop()
    states = load_states(Path(pair.opts.log_dir) / "sim_states.f64")
    t = states[:, 0]
    hold = states[(t > t_hold + 2.0) & (t < GPS_LOST_S)]
    assert t_hold + 4.0 < GPS_LOST_S, f"the hold began at {t_hold:.1f} s, too late to be judged"
    assert len(hold) and np.all(np.abs(hold[:, Z] - 5.0) < 1.0)        # the truth, flown on the estimate
    assert math.isclose(states[-1, Z], 0.0, abs_tol=0.05)               # landed
    rep = build_report(pair.opts.log_dir)                                # the estimate beside the truth
    e = rep["estimate"]
    assert e["ticks"] > 0.9 * len(states) / 2                            # a row a tick (two physics steps a tick)
    assert 0.0 < e["altitude_m"]["max"] < 1.0 and e["tilt_deg"]["max"] < 5.0
    assert "Estimate vs truth" in format_report(rep)
    assert any(p.endswith("report_estimate.png") for p in write_plots(rep, Path(pair.opts.log_dir) / "report"))
