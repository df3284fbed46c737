"""Sensor faults as a campaign axis: a campaign's [sensor_faults] table names specs, the input sensor_fault picks one
and the flight flies it (its row says which, and what the estimator and the autopilot made of it); a heat map takes
the names as an axis, in the table's order."""

from __future__ import annotations

from dataclasses import fields

import pytest

from hexlink.campaign.report import _axis, write_plots
from hexlink.campaign.runner import run_campaign
from hexlink.campaign.spec import CampaignError, from_dict, load_campaign, shipped
from hexlink.campaign.table import read_results
from sim.sensors.faults import parse_sensor_faults

RAW = {"mission": "takeoff-hold-land", "sensors": "raw"}
FAULTS = {"none": "", "bias": "imu_bias_step@19=0:0:1"}


def test_a_named_fault_becomes_the_flights_sensor_faults_and_both_are_in_its_inputs():
    spec = from_dict({"name": "t", "base": RAW, "sensor_faults": FAULTS,
                      "grid": {"controller": ["smc", "pid"], "sensor_fault": ["none", "bias"]}})
    got = {(f.inputs["controller"], f.inputs["sensor_fault"]): f.inputs["sensor_faults"] for f in spec.flights()}
    assert got == {("smc", "none"): "", ("smc", "bias"): FAULTS["bias"], ("pid", "none"): "",
                   ("pid", "bias"): FAULTS["bias"]}
    assert len({f.key for f in spec.flights()}) == 4


@pytest.mark.parametrize("data, words", [
    ({"base": RAW, "sensor_faults": FAULTS, "grid": {"sensor_fault": ["none", "gone"]}},
     "sensor_fault = 'gone' is not a name of the [sensor_faults] table"),
    ({"base": RAW, "grid": {"sensor_fault": ["none"]}}, "not a name of the [sensor_faults] table; known: []"),
    ({"base": RAW, "sensor_faults": {"x": "gps_gone@3"}, "grid": {"sensor_fault": ["x"]}},
     "[sensor_faults] x: sensor faults: unknown kind 'gps_gone'"),
    ({"base": RAW, "sensor_faults": {"x": 3}}, "[sensor_faults] x: a spec string"),
    ({"base": RAW, "sensor_faults": "gps_lost@3"}, "[sensor_faults]: a table of names"),
    ({"base": {**RAW, "sensor_faults": "gps_lost@3"}, "sensor_faults": FAULTS, "grid": {"sensor_fault": ["none"]}},
     "sensor_fault (a name of [sensor_faults]) or sensor_faults, not both"),
    ({"base": {"mission": "takeoff-hold-land"}, "sensor_faults": FAULTS, "grid": {"sensor_fault": ["bias"]}},
     "need sensors = 'raw'"),
])
def test_a_bad_named_fault_is_refused_naming_the_file(data, words):
    with pytest.raises(CampaignError) as err:
        from_dict({"name": "t", **data}, "bad.toml")
    assert words in str(err.value) and "bad.toml" in str(err.value), str(err.value)


def test_the_shipped_estimator_faults_campaign_names_real_faults_inside_the_hold():
    spec = load_campaign(shipped()["estimator-faults"])
    assert set(spec.grid["sensor_fault"]) == set(spec.sensor_faults) and "none" in spec.sensor_faults
    assert spec.grid["gps_latency_s"] == [0.1, 0.2, 0.4]
    for name, text in spec.sensor_faults.items():
        if name != "none":                  # each starts inside the 10 s hold, which starts near 16.6 s
            faults = parse_sensor_faults(text)
            events = [e for f in fields(faults) for e in getattr(faults, f.name)]
            assert events and all(17.0 < e.t_start_s < 26.0 for e in events), name


def test_a_heat_map_takes_named_faults_as_an_axis_in_the_tables_order(tmp_path):
    spec = from_dict({"name": "t", "base": RAW, "sensor_faults": {"z": "", "m": "gps_lost@30", "a": "gps_lost@20"},
                      "grid": [{"controller": ["smc", "pid"], "gps_latency_s": [0.1, 0.2], "sensor_fault": ["a", "z"]},
                               {"controller": ["smc"], "gps_latency_s": [0.2], "sensor_fault": ["m"]}],
                      "report": {"heatmap": ["sensor_fault", "gps_latency_s", "hold_iae"]}})
    rows = [{**f.inputs, "hold_iae": 0.5 + i, "error": None} for i, f in enumerate(spec.flights())]
    assert _axis(rows, spec, "sensor_fault") == ["z", "m", "a"] and _axis(rows, spec, "gps_latency_s") == [0.1, 0.2]
    assert _axis(rows, spec, "controller") == ["smc", "pid"]                          # a grid's names: its order
    written = write_plots(rows, spec, tmp_path)
    assert tmp_path / "heatmap.png" in written and (tmp_path / "heatmap.png").stat().st_size > 5000


def test_a_named_fault_is_flown_and_the_row_says_what_the_estimate_and_the_takeoff_did(tmp_path):
    # One flight: at a GPS latency of 0.1 s and seed 0 the first arming finds the estimate moving and the takeoff
    # is refused (the pilot disarms and arms again); the accelerometer's z bias at 19 s drives the estimate, and
    # the vehicle after it, up.
    spec = from_dict({"name": "t", "engine": "inprocess", "base": {**RAW, "controller": "smc", "gps_latency_s": 0.1,
                                                                   "seed": 0},
                      "sensor_faults": FAULTS, "grid": {"sensor_fault": ["bias"]}})
    (row,) = read_results(run_campaign(spec, tmp_path, workers=1, progress=False).results)
    assert row["error"] is None and row["sensor_fault"] == "bias" and row["sensor_faults"] == FAULTS["bias"]
    assert row["takeoff_retries"] > 0 and not row["takeoff_refused"] and row["reached"]
    assert 16.0 < row["hold_start_s"] < 19.0
    assert row["max_altitude_m"] > 7.0 and row["hold_iae"] > 5.0 and not row["success"]
    assert 0.0 < row["hold_iae_estimate"] < row["hold_iae"]          # it flew its estimate, not the truth
    assert row["hold_drift_max_m"] >= 0.0 and row["crashed"] is False
