"""Sensor faults as timeline steps: `do = "sensor KIND V..."` with at_s (from the start or after another sensor
step) and for_s, merged into the sensor-fault schedule the simulator starts with; a step whose time is only known in
flight is refused when the file is read."""

from __future__ import annotations

import tomllib

import pytest

from hexlink.scenario.runner import dump_toml
from hexlink.scenario.spec import ScenarioError, library_dir, load, parse
from sim.sensors.faults import SensorFaultSpec, parse_sensor_faults

RAW = {"name": "t", "duration_s": 60.0, "sitl": {"sensors": "raw"}}


def steps(*timeline: dict) -> dict:
    return {**RAW, "timeline": list(timeline)}


def test_a_sensor_step_is_the_fault_the_table_gives_at_the_time_the_timeline_gives():
    sc = parse(steps({"do": "arm", "at_s": 1},
                     {"id": "mag", "do": "sensor mag_offset 2e-5 0 -1e-5", "at_s": 10, "for_s": 5},
                     {"id": "glitch", "do": "sensor gps_glitch 20", "at_s": 2, "after": "mag"},
                     {"do": "sensor imu_bias_step 0 0 0.5 0 0 0.01", "at_s": 3.5, "after": "glitch", "for_s": 1},
                     {"do": "sensor baro_frozen", "at_s": 40}))
    assert [t for _, t in sc.fault_steps()] == [10.0, 12.0, 15.5, 40.0]
    assert sc.sensor_fault_spec() == parse_sensor_faults(
        "mag_offset@10-15=2e-5:0:-1e-5,gps_glitch@12=20,imu_bias_step@15.5-16.5=0:0:0.5:0:0:0.01,baro_frozen@40")


def test_the_table_and_the_steps_are_one_schedule_and_the_file_the_simulator_gets_reads_back_to_it():
    sc = parse({**steps({"do": "sensor gps_lost", "at_s": 30, "for_s": 10}, {"do": "sensor gps_lost", "at_s": 50}),
                "sensor_faults": {"gps_lost": [{"t_start_s": 5, "t_end_s": 6}], "imu_noise_x": [{"t_start_s": 1,
                                                                                                   "factor": 3}]}})
    want = parse_sensor_faults("gps_lost@5-6,gps_lost@30-40,gps_lost@50,imu_noise_x@1=3")
    assert sc.sensor_fault_spec() == want
    written = tomllib.loads(dump_toml({"sensor_faults": sc.sensor_fault_table()}))["sensor_faults"]
    assert SensorFaultSpec.from_dict(written) == want


def test_the_shipped_gps_loss_flies_the_schedule_its_table_form_did():
    sc = load(library_dir() / "ekf-gps-loss.toml")
    table_form = parse({**RAW, "sensor_faults": {"gps_lost": [{"t_start_s": 26}]}})
    assert sc.sensor_fault_spec() == table_form.sensor_fault_spec() == parse_sensor_faults("gps_lost@26")
    assert not sc.sensor_faults and [s.do for s, _ in sc.fault_steps()] == ["sensor gps_lost"]


def test_a_scenario_without_sensor_faults_writes_none():
    assert parse(steps({"do": "arm"})).sensor_fault_table() == {}


@pytest.mark.parametrize("timeline, says", [
    ([{"do": "arm", "id": "a"}, {"do": "sensor gps_lost", "after": "a"}],
     "after = 'a': that step runs when the vehicle acknowledges it"),
    ([{"do": "sensor gps_lost", "id": "g"}, {"do": "takeoff 5", "id": "t", "after": "g"},
      {"do": "sensor mag_stuck", "after": "t"}], "after = 't'"),
    ([{"do": "sensor gps_gone"}], "unknown sensor fault 'gps_gone'"),
    ([{"do": "sensor mag_stuck@1,gps_lost"}], "unknown sensor fault"),
    ([{"do": "sensor mag_offset 2e-5:0:0"}], "'2e-5:0:0' is not a number"),
    ([{"do": "sensor mag_offset 1 0 0"}], "tesla"),
    ([{"do": "sensor gps_lost 3"}], "gps_lost takes no value"),
    ([{"do": "sensor gps_glitch 1 2"}], "gps_glitch=N"),
    ([{"do": "sensor imu_noise_x nan"}], "imu_noise_x factor"),
    ([{"do": "sensor"}], "sensor takes a sensor fault's kind"),
    ([{"do": "sensor gps_lost", "for_s": 0}], "for_s must be a positive number"),
    ([{"do": "sensor gps_lost", "for_s": float("inf")}], "for_s must be a positive number"),
    ([{"do": "arm", "for_s": 3}], "for_s goes with a sensor step"),
    ([{"do": "sensor gps_lost", "at_s": 60}], "not before the flight's end"),
    ([{"do": "sensor gps_lost", "id": "g", "at_s": 50}, {"do": "sensor mag_stuck", "after": "g", "at_s": 10}],
     "start at 60 s"),
])
def test_a_bad_sensor_step_is_refused_at_load_naming_the_file_and_the_step(timeline, says):
    with pytest.raises(ScenarioError) as err:
        parse(steps(*timeline), "bad.toml")
    text = str(err.value)
    assert says in text and "bad.toml: timeline[" in text, text


def test_a_sensor_step_needs_the_raw_sensors():
    with pytest.raises(ScenarioError, match=r"bad.toml: timeline\[0\] .*set sensors = \"raw\""):
        parse({"name": "t", "duration_s": 60.0, "timeline": [{"do": "sensor gps_lost"}]}, "bad.toml")
