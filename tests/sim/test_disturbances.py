"""Disturbances as data: loading from a table, and each kind acting on the plant as specified."""

import math

import pytest

from firmware_model.control.control_law import ControlLaw
from firmware_model.control.controllers import Setpoint, SlidingModeController
from firmware_model.control.gains import load_preset
from hexlink.link.config import ConfigError
from sim.disturbances import DisturbanceSchedule, DisturbanceSpec, paper_disturbance
from sim.params import load_vehicle
from sim.simulator import Simulator
from tests.states import moved

SPEC = {
    "forces": [{"t_start_s": 1.0, "t_end_s": 1.1, "force_N": [2.0, 0.0, 0.0]}],
    "thrust": [{"t_start_s": 2.0, "factor": 0.7}],
    "jumps": [{"t_s": 3.0, "position_m": [0.0, 0.0, -1.0], "euler_rad": [0.01, 0.0, 0.0]}],
    "wind": {"steady_mps": [3.0, 0.0, 0.0], "gust_amplitude_mps": [1.0, 0.0, 0.0], "gust_period_s": 2.0,
             "seed": 4},
}


def test_spec_loads_from_a_table_and_evaluates():
    spec = DisturbanceSpec.from_dict(SPEC)
    sched = DisturbanceSchedule(spec)
    assert sched.at(0.5)[0] == 0.0 and sched.at(1.05)[0] == 2.0 and sched.at(1.2)[0] == 0.0  # impulse
    assert sched.at(1.9)[6] == 1.0 and sched.at(2.0)[6] == 0.7
    winds = [sched.at(t)[7] for t in (0.0, 0.5, 1.0, 1.5)]
    assert all(2.0 - 1e-9 <= w <= 4.0 + 1e-9 for w in winds) and len(set(winds)) > 1
    assert sched.jumps_due(2.9) == [] and len(sched.jumps_due(3.0)) == 1 and sched.jumps_due(5.0) == []
    # same seed, same gusts
    assert DisturbanceSchedule(spec).at(0.7) == sched.at(0.7)


def test_bad_spec_is_rejected():
    with pytest.raises(ConfigError):
        DisturbanceSpec.from_dict({"forces": [{"t_start_s": 1.0, "force_N": [1.0, 2.0]}]})
    with pytest.raises(ConfigError):
        DisturbanceSpec.from_dict({"gusts": []})
    with pytest.raises(ConfigError):
        paper_disturbance("earthquake", 1.83, 9.8)


def _hover_flight(spec: DisturbanceSpec, seconds: float = 4.0) -> Simulator:
    v = load_vehicle()
    law = ControlLaw(SlidingModeController(load_preset("default").smc, v), v)
    sim = Simulator(v, "rigid_body", 1.0 / 800, spec)
    for _ in range(int(seconds * 400)):
        sim.set_command(law.tick(sim.sensor_frame(), Setpoint(z=2.0), 1.0 / 400))
        sim.advance(2)
    return sim


def test_wind_pushes_the_vehicle_downwind_through_drag():
    calm = _hover_flight(DisturbanceSpec())
    windy = _hover_flight(DisturbanceSpec.from_dict({"wind": {"steady_mps": [5.0, 0.0, 0.0]}}))
    assert abs(calm.x[0]) < 1e-6
    assert windy.x[0] > 0.5          # no position loop yet: it drifts north with the wind


def test_load_force_and_thrust_loss_act_on_altitude():
    v = load_vehicle()
    for kind in ("load", "loss"):
        spec = paper_disturbance(kind, v.body.mass_kg, v.body.gravity_mps2, t_d=0.0)
        sim = Simulator(v, "paper", 1e-3, spec)
        sim.x = moved(sim.x, 2, 10.0)
        w2 = v.hover_omega_radps ** 2
        sim.set_command([w2] * 6)
        sim.advance(500)
        # hover thrust minus 30 % of the weight: falls at 0.3 g (the pi/180 N m torques of both
        # readings tilt it by a few degrees in 0.5 s, which costs a little more height)
        drop = 10.0 - sim.x[2]
        assert drop == pytest.approx(0.5 * 0.3 * v.body.gravity_mps2 * 0.25, rel=0.01)


def test_jump_moves_state_but_not_velocity():
    v = load_vehicle()
    for fidelity in ("paper", "rigid_body"):
        sim = Simulator(v, fidelity, 1e-3, paper_disturbance("jump", v.body.mass_kg, 9.8, t_d=0.0))
        sim.x = moved(sim.x, 2, 5.0)
        if fidelity == "rigid_body":
            sim.x = moved(sim.x, slice(13, 19), [v.hover_omega_radps] * 6)
        sim.set_command([v.hover_omega_radps ** 2] * 6)
        sim.advance(1)
        s = sim.euler_state()
        assert s[2] == pytest.approx(3.5, abs=1e-4)
        assert s[6] == pytest.approx(math.pi / 180, abs=1e-4)
        assert abs(s[5]) < 1e-3
