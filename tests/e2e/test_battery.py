"""The battery over real MAVLink, lockstep: the simulator's pack reaches the controller on the sim link, ground
stations read it in SYS_STATUS and BATTERY_STATUS (pymavlink), a small pack runs low in a hover and the
low-battery failsafe lands the vehicle, which disarms; and a simulator that sends no battery messages leaves the
pack unknown. Instances: free ones, chosen by the fixtures; every wait bounded."""

from __future__ import annotations

import json
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink.link.endpoints import Instance
from hexlink.testing.check_fc import Session

pytestmark = pytest.mark.slow

SMALL_PACK = {"BATT_CAPACITY": 100, "BATT_LOW_MAH": 60, "BATT_CRT_MAH": 0, "BATT_FS_LOW_ACT": 1}


def test_a_small_pack_runs_low_in_a_hover_and_the_failsafe_lands_and_disarms(start_pair, ground_station, tmp_path):
    parm = tmp_path / "battery.parm"
    parm.write_text("".join(f"{name} {value}\n" for name, value in SMALL_PACK.items()))
    pair = start_pair(speedup=2.0, vehicle_set=("battery.capacity_mah=100",), params=str(parm))
    v = ground_station(pair.opts.instance)
    v.wait(lambda v: v.prearm_ok and "BATTERY_STATUS" in v.latest, 20, "pre-arm ok and a BATTERY_STATUS")
    ss, bs = v.latest["SYS_STATUS"], v.latest["BATTERY_STATUS"]
    battery = mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    assert ss.onboard_control_sensors_present & ss.onboard_control_sensors_health & battery
    assert 16500 < ss.voltage_battery <= 16800 and 0 <= ss.current_battery < 100 and ss.battery_remaining == 100
    assert bs.voltages[0] == ss.voltage_battery or abs(bs.voltages[0] - ss.voltage_battery) < 20
    assert bs.voltages[1:] == [65535] * 9 and bs.current_consumed >= 0
    assert v.set_mode("GUIDED") == 0 and v.arm() == 0 and v.takeoff(5) == 0
    v.wait_sim_until(lambda v: v.altitude_m > 4.8, 15, "5 m", wall_timeout_s=60)
    v.wait_sim_until(lambda v: v.latest["SYS_STATUS"].current_battery > 1000, 5, "the hover's current",
                     wall_timeout_s=20)
    assert 1100 < v.latest["SYS_STATUS"].current_battery < 1500                 # about 13 A
    v.wait_sim_until(lambda v: any(t.startswith("Battery 1 is low") for t in v.statustexts), 20,
                     "the low-battery failsafe", wall_timeout_s=60)
    low = next(t for t in v.statustexts if t.startswith("Battery 1 is low"))
    used = int(low.split("used ")[1].split()[0])
    assert 40 <= used <= 43                                  # BATT_CAPACITY 100 - BATT_LOW_MAH 60, at 10 Hz
    v.wait_mode("LAND", timeout=2, wall_timeout_s=20)
    assert "Battery Failsafe - LAND" in v.statustexts
    v.wait_sim_until(lambda v: v.latest["BATTERY_STATUS"].charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_LOW
                     and not v.latest["SYS_STATUS"].onboard_control_sensors_health & battery, 3,
                     "the pack reported low", wall_timeout_s=20)
    assert v.heartbeat.system_status == mavlink.MAV_STATE_CRITICAL
    v.wait_disarmed(timeout=20, wall_timeout_s=60)
    assert any("Land complete" in t for t in v.statustexts)
    v.close()
    pair.stop()
    flight = pair.flight()
    fc, sim = flight.summary["fc"], flight.summary["sim"]
    assert fc["battery_reports"] > 100 and fc["rejected_battery"] == 0
    assert 60 < sim["battery"]["consumed_mah"] < 100 and 14.5 < sim["battery"]["voltage_v"] < 16.0
    assert json.loads((flight.log_dir / "sim_summary.json").read_text())["battery"]["consumed_mah"] > used


def test_a_simulator_without_battery_messages_leaves_the_pack_unknown(process, ground_station, free_instance):
    """An older simulator (here the contract checker's, which sends frames only): the controller flies on, and
    ground stations see the battery as ArduPilot shows it with no monitor."""
    n = free_instance()
    fc = process("fc", "--instance", str(n), "--quiet")
    assert fc.wait_for("fc ready", 30), fc.last_error()
    v = ground_station(n)
    v.wait(lambda v: "SYS_STATUS" in v.latest, 20, "SYS_STATUS")
    sim = Session(Instance(n).fc_sim_addr, Instance(n).system_id, 400.0, 0.5, 0.2)
    try:
        end = time.monotonic() + 3.0
        while time.monotonic() < end:                          # 3 s of frames, answered one by one
            t, data = sim.next_frame()
            reply, _ = sim.ask(data, t)
            assert reply is not None
        v.wait(lambda v: v.latest["SYS_STATUS"].onboard_control_sensors_health
               & mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO, 10, "the sensors healthy: frames arriving")
        v.pump(1.5)
    finally:
        sim.close()
    ss = v.latest["SYS_STATUS"]
    assert (ss.voltage_battery, ss.current_battery, ss.battery_remaining) == (65535, -1, -1)
    assert not ss.onboard_control_sensors_present & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    assert "BATTERY_STATUS" not in v.latest                    # none sent without a monitor, as ArduPilot
