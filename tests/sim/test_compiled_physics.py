"""The simulator's compiled rigid-body step (sim.compiled) gives the plain step's floats, bit for bit, in every path
the simulator takes: one call per tick under a constant schedule, one call per step where a disturbance changes
with time, across state jumps and motor failures, and at a frame rate that changes (ArduPilot's JSON link)."""

from __future__ import annotations

import random
import subprocess
import sys

import pytest

from sim.disturbances import DisturbanceSpec, ForceTorque, MotorFailure, StateJump, ThrustScale, Wind
from sim.options import COMPILED_FROM_S, SimOptions
from sim.params import load_vehicle
from sim.simulator import Simulator

VEHICLE = load_vehicle()
HOVERISH = 1610.0


def _pair(spec: DisturbanceSpec | None, dt: float = 1.0 / 800.0) -> tuple[Simulator, Simulator]:
    return (Simulator(VEHICLE, physics_dt=dt, disturbances=spec),
            Simulator(VEHICLE, physics_dt=dt, disturbances=spec, compiled_step=False))


def _fly(spec: DisturbanceSpec | None, ticks: int, substeps: int = 2) -> tuple[Simulator, Simulator]:
    """Both simulators through the same PWMs (a climb, then a random walk around hover), compared every tick: the
    compiled one a tick's steps at a time, the plain one step by step (the reference)."""
    fast, plain = _pair(spec)
    rng = random.Random(7)
    for k in range(ticks):
        pwm = [HOVERISH + 150.0 if k < 300 else HOVERISH + rng.uniform(-60.0, 60.0) for _ in range(6)]
        fast.set_pwm(pwm)
        fast.advance(substeps)
        plain.set_pwm(pwm)
        for _ in range(substeps):
            plain.advance(1)
        assert fast.x == plain.x, f"tick {k}: the compiled state differs from the plain one"
        assert fast.t == plain.t and fast.steps == plain.steps
    return fast, plain


def test_a_constant_schedule_flies_the_same_floats_in_one_call_per_tick():
    fast, _ = _fly(None, 1200)
    assert fast.x[2] > 1.0                          # it flew: the comparison is not of a vehicle at rest


def test_the_steps_before_a_jump_or_a_motor_failure_are_not_taken_in_one_call():
    # Due at a step's start that is not a tick's first: batching the tick's steps would apply them a step late.
    h = 1.0 / 800.0
    spec = DisturbanceSpec(jumps=(StateJump(t_s=401 * h, position_m=(0.5, 0.0, 0.3), euler_rad=(0.1, 0.0, 0.0)),),
                           motors=(MotorFailure(t_start_s=601 * h, motor=2, factor=0.5),))
    fast, _ = _fly(spec, 600)
    assert fast.disturbances.next_jump_s() == float("inf")


def test_changing_disturbances_fly_the_same_floats_step_by_step():
    spec = DisturbanceSpec(forces=(ForceTorque(t_start_s=0.4, t_end_s=0.6, force_N=(2.0, -1.0, 0.0),
                                               torque_Nm=(0.0, 0.05, 0.0)),),
                           thrust=(ThrustScale(t_start_s=0.8, factor=0.9),),
                           wind=Wind(steady_mps=(1.0, 0.0, 0.0), gust_amplitude_mps=(1.0, 0.5, 0.2), seed=3))
    _fly(spec, 600)


@pytest.mark.parametrize("substeps", [1, 3])
def test_any_number_of_substeps(substeps):
    _fly(None, 300, substeps)


def test_a_changing_frame_rate_flies_the_same_floats():
    fast, plain = _pair(None)
    rng = random.Random(3)
    for k in range(800):
        dt = rng.choice((1.0 / 800.0, 1.0 / 1200.0, 1.0 / 400.0))
        for s in (fast, plain):
            s.set_pwm([HOVERISH + 100.0] * 6)
            s.advance_by(dt, 1 + k % 2)
        assert fast.x == plain.x, k
    assert fast.x[2] > 0.5


def test_the_simulator_process_loads_the_compiled_step_without_scipy_and_scipy_still_imports_after():
    code = ("import sys; from sim.params import load_vehicle; from sim.simulator import Simulator; "
            "s = Simulator(load_vehicle()); s.prepare(probe_blas=False); print('scipy.linalg' in sys.modules); "
            "import scipy.linalg; print(scipy.linalg.norm([3.0, 4.0]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.split() == ["False", "5.0"]


def test_auto_flies_the_compiled_step_only_where_loading_it_pays():
    fast = dict(clock="lockstep", speedup=0.0)
    assert SimOptions(**fast).compiled_physics()                                  # no --duration: may be long
    assert SimOptions(**fast, duration=COMPILED_FROM_S).compiled_physics()
    assert not SimOptions(**fast, duration=20.0).compiled_physics()               # a short flight: plain
    assert not SimOptions(clock="lockstep", speedup=1.0).compiled_physics()       # paced: the CPU is idle anyway
    assert not SimOptions(clock="realtime").compiled_physics()
    assert SimOptions(protocol="ardupilot-json").compiled_physics()               # a real firmware's long flights
    assert SimOptions(**fast, duration=1.0, physics_step="compiled").compiled_physics()
    assert not SimOptions(**fast, physics_step="plain").compiled_physics()
    with pytest.raises(ValueError, match="--physics-step"):
        SimOptions(physics_step="fast")
