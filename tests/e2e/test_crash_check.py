"""The crash check over real MAVLink: absurd but accepted gains flip the vehicle, and the autopilot says
"Crash: disarming", stops the motors and counts it; so does a motor whose signal is lost under the PID. Instances
189 and 157; every wait bounded."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.slow


def test_absurd_gains_set_by_a_ground_station_end_in_crash_disarming(start_pair, ground_station):
    pair = start_pair(speedup=2.0)
    v = ground_station(pair.opts.instance)
    v.wait(lambda v: v.prearm_ok and "GLOBAL_POSITION_INT" in v.latest, 20, "pre-arm ok")
    assert v.set_mode("GUIDED") == 0 and v.arm() == 0 and v.takeoff(5) == 0
    v.wait(lambda v: v.altitude_m > 4.8, 30, "5 m")
    assert v.param_set("SMC_RLL_KD", 10000) == 10000 and v.param_set("SMC_RLL_LAMBDA", 1000) == 1000
    v.wait(lambda v: any("Crash: disarming" in t for t in v.statustexts), 30, "the crash check")
    v.wait(lambda v: not v.armed, 5, "disarmed")
    v.close()
    pair.stop()
    summary = pair.flight().summary["fc"]
    assert summary["crashes"] == 1


def test_a_motor_whose_signal_is_lost_tips_the_pid_over_and_the_crash_check_disarms(start_pair, ground_station,
                                                                                   tmp_path):
    """One ESC's signal blacked out in flight (its motor stops, from the simulator's disturbance file): the PID,
    which is never told, flies on tilted beyond 30 degrees off its level demand, and after 2 s the crash check
    disarms. The SMC holds within the threshold with the same failure (docs/campaigns.md, one motor out)."""
    failure = tmp_path / "motor.toml"
    failure.write_text("motors = [{t_start_s = 14.0, motor = 1}]\n")
    pair = start_pair(speedup=2.0, controller="pid", disturbances=str(failure))
    v = ground_station(pair.opts.instance)
    v.wait(lambda v: v.prearm_ok and "GLOBAL_POSITION_INT" in v.latest, 20, "pre-arm ok")
    assert v.set_mode("GUIDED") == 0 and v.arm() == 0 and v.takeoff(5) == 0
    v.wait(lambda v: v.altitude_m > 4.5, 30, "5 m")
    v.wait(lambda v: any("Crash: disarming" in t for t in v.statustexts), 40, "the crash check")
    v.wait(lambda v: not v.armed, 5, "disarmed")
    v.close()
    pair.stop()
    assert pair.flight().summary["fc"]["crashes"] == 1
