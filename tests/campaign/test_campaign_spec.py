"""Campaign files: checked whole when read, expanded to flights in a fixed order with keys from their inputs."""

from __future__ import annotations

import pytest

from hexlink.campaign.flights import run_spec
from hexlink.campaign.spec import CampaignError, from_dict, load_campaign, shipped


def spec(**kw):
    return from_dict({"name": "t", **kw})


@pytest.mark.parametrize("data, words", [
    ({"grdi": {}}, "unknown key"),
    ({"base": {"mass": 2.0}}, "unknown flight input 'mass'"),
    ({"grid": {"loss": []}}, "non-empty list"),
    ({"grid": {"loss": 0.1}}, "non-empty list"),
    ({"random": {"n": 3, "mass_kg": {"gauss": [1, 2]}}}, "unknown distribution"),
    ({"random": {"n": 3, "mass_kg": {"uniform": [3, 2]}}}, "low <= high"),
    ({"random": {"n": 3, "mass_kg": {"uniform": [1]}}}, "two finite numbers"),
    ({"random": {"n": 0, "mass_kg": {"uniform": [1, 2]}}}, "n must be"),
    ({"base": {"loss": 0.1}, "grid": {"loss": [0.2]}}, "given twice"),
    ({"grid": {"controller": ["smc", "lqr"]}}, "controller 'lqr'"),
    ({"grid": {"loss": [0.1, 1.5]}}, "probability"),
    ({"base": {"mass_kg": -1}}, "mass_kg"),
    ({"base": {"reference": "z=50000"}}, "out of range"),
    ({"base": {"reference": "z=five"}}, "not a number"),
    ({"engine": "gpu"}, "engine"),
    ({"grid": {"loss": [0.1, 0.1]}}, "same inputs"),
    ({"seeds": {"count": 2, "step": 1}}, "unknown key"),
    ({"seeds": {"count": "3"}}, "whole numbers"),
    ({"random": {"n": 2, "seed": [1], "mass_kg": {"uniform": [1, 2]}}}, "seed must be"),
    ({"base": 5}, r"\[base\] must be a table"),
    ({"grid": ["a"]}, "grid is a table"),
    ({"report": "abc"}, "report"),
    ({"report": {"by": "controller"}}, "list of names"),
    ({"report": {"heatmap": ["loss", "iae_z"]}}, "heatmap"),
    ({"base": {"controller": ["smc"]}}, "a string"),
    ({"base": {"substeps": "abc"}}, "whole number"),
    ({"base": {"substeps": 0}}, "whole number"),
    ({"base": {"seed": -1}}, "whole number"),
    ({"base": {"seed": True}}, "whole number"),
    ({"base": {"preset": "bogus"}}, "preset 'bogus'"),
    ({"base": {"vehicle.body.nosuch": 1.0}}, "unknown key"),
    ({"base": {"gain.smc.roll.nosuch": 1.0}}, "unknown key"),
    ({"base": {"noise": "false"}}, "true or false"),
    ({"base": {"motor_out": 1, "motor_out_s": 30.0, "duration_s": 10}}, "within the flight"),
    ({"base": {"motor_out": 1, "motor_factor": True}}, "motor_factor"),
    ({"base": {"faults": 5}}, "a string"),
    ({"base": {"mass_kg": 2.0}, "random": {"n": 2, "mass_kg": {"uniform": [1, 2]}}}, "given twice"),
    ({"base": {"seed": 1}, "seeds": {"count": 2}}, "given twice"),
    ({"random": {"n": 2, "seed": 1, "substeps": {"integers": [1.0, 6.0]}}}, "whole numbers"),
    ({"random": {"n": 2, "mass_kg": {"choice": [{"a": 1}]}}}, "plain values"),
    ({"grid": {"loss": [0, 0.0]}}, "same inputs"),
])
def test_bad_campaign_files_are_refused_with_the_key(data, words):
    with pytest.raises(CampaignError, match=words):
        spec(**data)


def test_flights_are_the_grids_union_times_the_sample_times_the_seeds_in_a_fixed_order():
    s = spec(base={"duration_s": 2}, grid=[{"controller": ["smc", "pid"], "loss": [0.0, 0.1]}, {"mass_kg": [3.0]}],
             random={"n": 3, "seed": 7, "inertia_scale": {"uniform": [0.5, 1.5]}}, seeds={"count": 2})
    flights = s.flights()
    assert len(flights) == (4 + 1) * 3 * 2
    assert [f.index for f in flights] == list(range(len(flights)))
    assert len({f.key for f in flights}) == len(flights)
    again = spec(base={"duration_s": 2}, grid=[{"controller": ["smc", "pid"], "loss": [0.0, 0.1]},
                                               {"mass_kg": [3.0]}],
                 random={"n": 3, "seed": 7, "inertia_scale": {"uniform": [0.5, 1.5]}}, seeds={"count": 2}).flights()
    assert [f.key for f in again] == [f.key for f in flights]        # same file, same flights, same keys
    scales = {f.inputs["inertia_scale"] for f in flights}
    assert len(scales) == 3 and all(0.5 <= v <= 1.5 for v in scales)
    other = spec(base={"duration_s": 2}, random={"n": 3, "seed": 8, "inertia_scale": {"uniform": [0.5, 1.5]}})
    assert {f.inputs["inertia_scale"] for f in other.flights()} != scales


def test_numbers_are_one_type_per_input_so_400_and_400_0_are_the_same_flight():
    a = spec(base={"rate_hz": 400, "seed": 2.0}).flights()[0]
    b = spec(base={"rate_hz": 400.0, "seed": 2}).flights()[0]
    assert a.key == b.key and a.inputs == {"rate_hz": 400.0, "seed": 2}
    assert isinstance(a.inputs["rate_hz"], float) and isinstance(a.inputs["seed"], int)


def test_inputs_reach_the_flight_description():
    s = run_spec({"controller": "pid_ff", "mass_kg": 4.0, "rate_hz": 250, "gain.pid.z.kp": 3.0, "disturbance": "noise",
                  "seed": 5, "vehicle.body.izz_kgm2": 0.2, "model.body.mass_kg": 2.0})
    assert (s.controller, s.feedforward, s.rate_hz) == ("pid", True, 250.0)
    assert s.vehicle.body.mass_kg == 4.0 and s.vehicle.body.izz_kgm2 == 0.2
    assert s.model.body.mass_kg == 2.0
    assert s.gains.z.kp == 3.0 and s.noise.seed == 5
    assert run_spec({"controller": "smc_true_mass", "mass_kg": 4.0}).model.body.mass_kg == 4.0
    assert run_spec({"rate_hz": 0}).rate_hz is None
    with pytest.raises(ValueError, match="unknown key"):
        run_spec({"gain.smc.roll.kd": 1.0})


def test_every_shipped_campaign_loads():
    assert {"paper", "paper-400hz"} <= set(shipped())
    for path in shipped().values():
        assert load_campaign(path).flights()
