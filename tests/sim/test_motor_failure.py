"""One motor out: the simulator's failed motor, the mixer without it, and what reallocation buys in flight."""

from __future__ import annotations

import math

import pytest

from firmware_model.airframe import load_fc_airframe
from firmware_model.control.mixer import Mixer
from firmware_model.reference import parse_reference
from hexlink.flight.closed_loop import RunSpec, run
from hexlink.link.config import ConfigError
from sim.disturbances import DisturbanceSpec, MotorFailure
from sim.params import load_vehicle
from sim.simulator import Simulator


def test_a_dead_motor_spins_down_with_its_lag_from_its_time_and_the_others_keep_their_command():
    vehicle = load_vehicle()
    dist = DisturbanceSpec(motors=(MotorFailure(t_start_s=0.05, motor=2, factor=0.0),
                                   MotorFailure(t_start_s=0.05, motor=5, factor=0.5)))
    sim = Simulator(vehicle, "rigid_body", 1e-3, dist)
    w = 600.0
    sim.set_command([w * w] * 6)
    sim.advance(50)                                # up to the failure: all six follow the command
    before = sim.x[13:19]
    assert max(before) - min(before) < 1e-9
    sim.advance(200)
    tau = vehicle.rotors.motor_time_constant_s
    speeds = sim.x[13:19]
    assert speeds[1] < before[1] * math.exp(-0.2 / tau) * 1.05 + 1e-6          # decays towards 0
    assert speeds[4] == pytest.approx(w * math.sqrt(0.5) + (before[4] - w * math.sqrt(0.5)) * math.exp(-0.2 / tau),
                                      rel=1e-3)
    for i in (0, 2, 3, 5):
        assert speeds[i] == pytest.approx(w + (before[i] - w) * math.exp(-0.2 / tau), rel=1e-6)
    sim.set_command([w * w] * 6)                   # a new command is still cut by the failed motors
    assert sim.u[1] == 0.0 and sim.u[4] == pytest.approx(w * math.sqrt(0.5))


def test_motor_failures_are_checked_and_read_from_a_disturbance_file():
    spec = DisturbanceSpec.from_dict({"motors": [{"t_start_s": 3.0, "motor": 4}]})
    assert spec.motors == (MotorFailure(3.0, 4, 0.0),)
    for bad in ({"t_start_s": 1.0, "motor": 7}, {"t_start_s": 1.0, "motor": 1, "factor": 1.5},
                {"t_start_s": -1.0, "motor": 1}):
        with pytest.raises(ConfigError):
            DisturbanceSpec.from_dict({"motors": [bad]})


def test_the_mixer_without_a_motor_gives_it_nothing_and_the_others_still_make_the_wrench():
    airframe = load_fc_airframe()
    m = airframe.body.mass_kg * airframe.body.gravity_mps2
    hover = (m, 0.05, -0.03, 0.0)
    for motor in range(1, 7):
        exact = Mixer(airframe.rotors, clip_low=False).without(motor)
        w2 = exact.rotor_speed_sq(*hover)
        assert w2[motor - 1] == 0.0
        assert exact.wrench(w2) == pytest.approx(hover, abs=1e-9)
        # The alternating-spin hexacopter's known limit: with five rotors the hover wrench needs the opposite rotor
        # all but stopped, which leaves no margin for attitude and yaw (so yaw is what a flight gives up).
        assert w2[(motor + 2) % 6] < 0.01 * max(w2)
        clipped = Mixer(airframe.rotors).without(motor).rotor_speed_sq(*hover)
        assert clipped[motor - 1] == 0.0 and min(clipped) >= 0.0
        assert exact.without(motor % 6 + 1).lost == {motor, motor % 6 + 1}
    with pytest.raises(ValueError):
        Mixer(airframe.rotors).without(0)


def test_reallocation_keeps_the_smc_hovering_closer_after_a_dead_motor():
    def fly(detect):
        spec = RunSpec(controller="smc", preset="default", fidelity="rigid_body", rate_hz=400, duration_s=8,
                       reference=parse_reference("z=5"), record_every=10, motor_detect_s=detect,
                       disturbance=DisturbanceSpec(motors=(MotorFailure(4.0, 1, 0.0),)))
        r = run(spec)
        after = r.t >= 4.0
        return float(4.99 - r.y[after, 0].min()), r.y[-1, 0]
    lost_blind, z_blind = fly(None)
    lost_known, z_known = fly(0.05)
    assert lost_known < lost_blind
    assert abs(z_known - 5.0) < 0.1 and z_blind > 4.0            # both still flying, the reallocated one on height
