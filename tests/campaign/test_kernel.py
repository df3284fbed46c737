"""The batch kernel against the per-vehicle path (closed_loop.run, the referee): the paper's experiments, mixed
batches, sensor-link faults and a takeoff-hold-land schedule flown both ways.

Both paths call the same functions for every law (the kernel compiles them with numba, fastmath off), so they agree
exactly: every IAE, time, state and wrench is asserted equal (==), bit for bit.
"""

from __future__ import annotations

import multiprocessing
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np
import pytest

from firmware_model.control.gains import load_preset
from firmware_model.control.plugin import Setpoint
from firmware_model.reference import Reference, parse_reference
from hexlink.experiments.paper import build_jobs
from hexlink.flight.closed_loop import AXES, RunSpec, run
from hexlink.flight.kernel import MAX_EVENTS, MAX_SEGMENTS, fly_batch, kernel_supports
from hexlink.link.faults import FaultSpec
from hexlink.link.rates import load_rates
from hexlink.scenario.spec import library, load
from sim.disturbances import (
    DisturbanceSpec,
    ForceTorque,
    MotorFailure,
    StateJump,
    ThrustScale,
    Wind,
    paper_disturbance,
)
from sim.noise import NoiseSpec, SensorNoise
from sim.params import load_vehicle

TAKEOFF_HOLD_LAND = parse_reference("0:z=0; 0.5:z=5; 2.5:z=5,yaw=20deg; 4:z=0")


def assert_agree(kernel, referee):
    for axis in AXES:
        assert kernel.iae[axis] == referee.iae[axis], axis
    np.testing.assert_array_equal(kernel.t, referee.t)
    np.testing.assert_array_equal(kernel.y, referee.y)
    np.testing.assert_array_equal(kernel.u, referee.u)
    assert kernel.lifted_off == referee.lifted_off
    assert kernel.mode == referee.mode


def short_paper_jobs(fidelity: str):
    """build_jobs at 500 Hz, 3 s each, the table disturbances moved from 10 s to 1.5 s (all kinds still act)."""
    jobs = build_jobs(rate_hz=500.0, fidelity=fidelity, duration_s=3.0, record_every=25)
    vehicle = load_vehicle()
    out = []
    for job in jobs:
        spec = job.spec
        if job.group == "tables":
            spec = replace(spec, disturbance=paper_disturbance(job.key, vehicle.body.mass_kg,
                                                               vehicle.body.gravity_mps2, 1.5))
        out.append((job, spec))
    return out


@pytest.mark.parametrize("fidelity", ["paper", "rigid_body"])
def test_paper_experiments_agree_with_the_per_vehicle_path(fidelity):
    jobs = short_paper_jobs(fidelity)
    kinds = {(j.group, j.controller) for j, _ in jobs}
    assert ("tables", "pid_ff_unclipped") in kinds and ("mass", "smc_true_mass") in kinds and len(jobs) == 55
    results = fly_batch([s for _, s in jobs], record_every=25)
    for (_, spec), got in zip(jobs, results):
        assert_agree(got, run(spec))
    by_key = {(j.group, j.key, j.controller): r for (j, _), r in zip(jobs, results)}
    # The disturbances act: each table's IAE differs from the undisturbed one.
    for dist in ("jump", "load", "loss", "noise"):
        assert by_key[("tables", dist, "smc")].iae["z"] != by_key[("tables", "none", "smc")].iae["z"]


def test_a_mixed_batch_gives_what_each_vehicle_gives_alone():
    vehicle = load_vehicle()
    gusty = DisturbanceSpec(wind=Wind(steady_mps=(1.0, 0.0, 0.0), gust_amplitude_mps=(1.0, 0.5, 0.2), seed=3))
    specs = [
        RunSpec(controller="smc", preset="default", fidelity="rigid_body", rate_hz=400.0, substeps=2,
                duration_s=2.0, reference=TAKEOFF_HOLD_LAND, disturbance=gusty, noise=NoiseSpec(seed=5)),
        RunSpec(controller="pid", preset="default", fidelity="rigid_body", rate_hz=500.0, duration_s=2.5,
                vehicle=vehicle.with_body(mass_kg=2.4), link=FaultSpec(loss=0.2, delay_s=0.004, seed=9)),
        RunSpec(controller="pid", feedforward=True, fidelity="paper", rate_hz=250.0, duration_s=1.5,
                delay_s=0.008, noise=NoiseSpec(seed=6)),
        RunSpec(controller="smc", fidelity="paper", rate_hz=1000.0, duration_s=1.0,
                vehicle=vehicle.with_inertia_scale(1.5), model=vehicle.with_body(mass_kg=2.0).airframe()),
        RunSpec(controller="smc", preset="default", fidelity="rigid_body", rate_hz=400.0, substeps=2,
                duration_s=2.0, reference=TAKEOFF_HOLD_LAND, disturbance=gusty, noise=NoiseSpec(seed=7)),
    ]
    together = fly_batch(specs, record_every=10)
    for spec, got in zip(specs, together):
        (alone,) = fly_batch([spec], record_every=10)
        assert got.iae == alone.iae
        np.testing.assert_array_equal(got.y, alone.y)
        assert_agree(got, run(replace(spec, record_every=10)))
    assert together[0].iae != together[4].iae          # only the noise seed differs between these two


def test_plants_without_motor_lag_or_with_a_rotor_speed_limit():
    vehicle = load_vehicle()
    no_lag = replace(vehicle, rotors=replace(vehicle.rotors, motor_time_constant_s=0.0))
    limited = replace(vehicle, rotors=replace(vehicle.rotors, limit_rotor_speed=True, omega_max_radps=700.0))
    specs = [RunSpec(controller="pid", preset="default", fidelity="rigid_body", rate_hz=400.0, duration_s=2.0,
                     vehicle=no_lag, record_every=7),
             RunSpec(controller="smc", fidelity="paper", rate_hz=1000.0, duration_s=2.0, vehicle=limited,
                     record_every=7)]
    for spec, got in zip(specs, fly_batch(specs, record_every=7)):
        assert_agree(got, run(spec))


def test_one_thread_and_all_threads_agree():
    specs = [RunSpec(controller=c, preset="default", fidelity="rigid_body", rate_hz=500.0, substeps=2,
                     duration_s=1.0, noise=NoiseSpec(seed=k)) for k, c in enumerate(["smc", "pid"] * 5)]
    a = fly_batch(specs, record_every=50, parallel=True)
    b = fly_batch(specs, record_every=50, parallel=False)
    for x, y in zip(a, b):
        assert x.iae == y.iae
        np.testing.assert_array_equal(x.y, y.y)


@pytest.mark.parametrize("link", [
    FaultSpec(loss=0.3, seed=1),
    FaultSpec(delay_s=0.02, jitter_s=0.006, seed=2),
    FaultSpec(loss=0.4, delay_s=0.05, jitter_s=0.015, seed=3),
    FaultSpec(loss=0.2, delay_s=0.01, jitter_s=0.005, jitter_dist="normal", seed=4),
])
def test_sensor_link_faults_agree(link):
    spec = RunSpec(controller="pid", preset="default", fidelity="rigid_body", rate_hz=400.0, substeps=2,
                   duration_s=3.0, reference=TAKEOFF_HOLD_LAND, link=link, record_every=5)
    clean = run(replace(spec, link=None))
    referee = run(spec)
    assert referee.iae["z"] != clean.iae["z"]             # the faults act
    (got,) = fly_batch([spec], record_every=5)
    assert_agree(got, referee)


def test_a_lost_sensor_link_never_ticks_the_controller():
    spec = RunSpec(controller="smc", preset="default", fidelity="rigid_body", rate_hz=400.0, duration_s=1.0,
                   reference=TAKEOFF_HOLD_LAND, link=FaultSpec(loss=1.0), record_every=10)
    for res in (run(spec), fly_batch([spec], record_every=10)[0]):
        assert not res.lifted_off
        assert np.all(res.u == 0.0)


def test_takeoff_hold_land_trajectory_flown_both_ways():
    spec = RunSpec(controller="smc", preset="default", fidelity="rigid_body", rate_hz=400.0, substeps=2,
                   duration_s=7.0, reference=TAKEOFF_HOLD_LAND, record_every=1)
    referee = run(spec)
    (got,) = fly_batch([spec], record_every=1)
    assert len(got.t) == 7 * 800 + 1
    assert_agree(got, referee)
    assert got.y[:, 0].max() > 4.5 and got.y[-1, 0] < 0.5          # it flew up and came down


def test_without_record_every_the_traces_are_the_first_and_last_state():
    spec = RunSpec(controller="smc", fidelity="paper", rate_hz=500.0, duration_s=1.0)
    (got,) = fly_batch([spec])
    referee = run(replace(spec, record_every=10 ** 9))
    assert_agree(got, referee)
    assert len(got.t) == 2 and got.t[-1] == pytest.approx(1.0)


def test_what_the_kernel_cannot_fly():
    assert kernel_supports(RunSpec(rate_hz=500.0)) is None
    assert "continuous" in kernel_supports(RunSpec())
    assert "wire" in kernel_supports(RunSpec(rate_hz=500.0, wire=True))
    assert "plug-in" in kernel_supports(RunSpec(rate_hz=500.0, controller="userpkg.good:Thrust"))
    with pytest.raises(ValueError, match="continuous"):
        fly_batch([RunSpec(rate_hz=500.0), RunSpec()])
    assert fly_batch([]) == []


def _fly_one_in_a_child(seed: int) -> float:
    return fly_batch([RunSpec(rate_hz=500.0, duration_s=0.2, noise=NoiseSpec(seed=seed))] * 2)[0].iae["z"]


def test_a_process_pool_forked_after_a_batch_still_flies():
    here = _fly_one_in_a_child(1)
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork")) as pool:
        assert pool.submit(_fly_one_in_a_child, 1).result(timeout=120) == here


def test_noise_rows_are_the_draws():
    a, b = SensorNoise(NoiseSpec(seed=4)), SensorNoise(NoiseSpec(seed=4))
    drawn = np.array([a.draw() for _ in range(5000)])
    rows = np.concatenate([b.draw_rows(7), b.draw_rows(4090), b.draw_rows(903)])
    np.testing.assert_array_equal(drawn, rows)
    c = SensorNoise(NoiseSpec(seed=4))
    mixed = np.concatenate([c.draw_rows(3), [c.draw() for _ in range(4100)], c.draw_rows(897)])
    np.testing.assert_array_equal(drawn, mixed)


def test_numba_loads_only_where_compiled_code_runs():
    """Importing the processes, the CLI and the in-process loop loads no numba (a ground-station command pays
    nothing for it); the flight controller never loads it; the simulator does at a rigid body's first step (its
    compiled step, sim.compiled), and not for the paper's plant."""
    code = ("import sys, sim.process, firmware_model.process, hexlink.cli, hexlink.flight.closed_loop; "
            "print('numba' in sys.modules); from sim.simulator import Simulator; from sim.params import load_vehicle; "
            "Simulator(load_vehicle(), 'paper').advance(2); s = Simulator(load_vehicle()); "
            "print('numba' in sys.modules); s.advance(2); print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.split() == ["False", "False", "True"]



def test_each_vehicle_flies_its_own_gains():
    smc = load_preset("default").smc
    pid = load_preset("default").pid
    specs = [RunSpec(controller="smc", preset="default", fidelity="rigid_body", rate_hz=400.0, duration_s=2.0,
                     reference=TAKEOFF_HOLD_LAND, record_every=20,
                     gains=replace(smc, z=replace(smc.z, lam=smc.z.lam * s))) for s in (0.5, 1.0, 2.0)]
    specs.append(RunSpec(controller="pid", preset="default", fidelity="rigid_body", rate_hz=400.0, duration_s=2.0,
                         reference=TAKEOFF_HOLD_LAND, record_every=20, gains=replace(pid, z=replace(pid.z, kp=3.0))))
    results = fly_batch(specs, record_every=20)
    for spec, got in zip(specs, results):
        assert_agree(got, run(spec))
    assert results[1].iae == fly_batch([replace(specs[1], gains=None)], record_every=20)[0].iae
    assert len({r.iae["z"] for r in results}) == 4
    with pytest.raises(ValueError, match="do not fit"):
        run(RunSpec(controller="pid", rate_hz=400.0, gains=smc))


@pytest.mark.parametrize("name", ["paper-step", "paper-attitude-steps", "paper-loss-of-lift"])
def test_the_scripted_scenarios_flown_both_ways(name):
    """The shipped scenarios that fly a scripted reference, as their SITL flies them (its default rates, plant,
    controller, disturbance), for 12 s: the per-vehicle sampled loop and the kernel trace the same trajectory."""
    (path,) = [p for p in library() if load(p).name == name]
    sitl = load(path).sitl
    rates, vehicle = load_rates(), load_vehicle()
    kind = sitl.get("paper_disturbance")
    dist = (paper_disturbance(kind, vehicle.body.mass_kg, vehicle.body.gravity_mps2, float(sitl.get(
        "disturbance_time", 10.0))) if kind else DisturbanceSpec())
    spec = RunSpec(controller=str(sitl.get("controller", "smc")), preset=str(sitl.get("preset", "default")),
                   fidelity=str(sitl.get("plant", "rigid_body")), rate_hz=rates.controller_hz,
                   substeps=rates.physics_substeps, duration_s=12.0, reference=parse_reference(sitl["reference"]),
                   disturbance=dist, record_every=4)
    (got,) = fly_batch([spec], record_every=4)
    assert_agree(got, run(spec))


@pytest.mark.parametrize("fidelity", ["rigid_body", "paper"])
def test_one_motor_out_agrees_with_the_per_vehicle_path(fidelity):
    """A dead or damaged motor, the controller told (or never told) of it, with and without an added delay."""
    specs = []
    for motor, factor, detect, delay in ((1, 0.0, None, 0.0), (4, 0.0, 0.05, 0.0), (2, 0.5, 0.05, 0.0025),
                                         (6, 0.0, 0.0, 0.0025)):
        for controller in ("smc", "pid"):
            specs.append(RunSpec(controller=controller, preset="default", fidelity=fidelity, rate_hz=400,
                                 duration_s=3.0, reference=parse_reference("z=3"), record_every=5, delay_s=delay,
                                 disturbance=DisturbanceSpec(motors=(MotorFailure(1.2, motor, factor),)),
                                 motor_detect_s=detect))
    for spec, got in zip(specs, fly_batch(specs, record_every=5)):
        assert_agree(got, run(spec))
    two_times = replace(specs[0], disturbance=DisturbanceSpec(motors=(MotorFailure(1.0, 1), MotorFailure(2.0, 2))))
    assert "more than one time" in kernel_supports(two_times)


@pytest.mark.parametrize("fidelity", ["rigid_body", "paper"])
def test_every_disturbance_kind_and_full_tables_agree(fidelity):
    """Forces, thrust factors and state jumps filling the kernel's event tables, gusts, and a reference schedule of
    the most segments it takes; one more event or segment is flown in-process instead."""
    forces = tuple(ForceTorque(0.2 + 0.15 * k, 0.3 + 0.15 * k, (0.5, -0.3, 1.5), (0.01, 0.0, -0.02))
                   for k in range(MAX_EVENTS))
    thrust = tuple(ThrustScale(0.25 + 0.2 * k, 0.9, 0.3 + 0.2 * k) for k in range(MAX_EVENTS))
    jumps = tuple(StateJump(0.3 + 0.17 * k, (0.01, -0.02, 0.03), (0.004, -0.002, 0.01)) for k in range(MAX_EVENTS))
    wind = Wind(steady_mps=(0.5, -0.2, 0.0), gust_amplitude_mps=(0.8, 0.4, 0.1), gust_period_s=1.5, seed=7)
    schedule = Reference(tuple((0.05 * k, Setpoint(z=1.0 + 0.1 * (k % 5), yaw=0.01 * k))
                               for k in range(MAX_SEGMENTS)))
    spec = RunSpec(controller="pid", preset="default", fidelity=fidelity, rate_hz=400.0, duration_s=2.0,
                   reference=schedule, record_every=3,
                   disturbance=DisturbanceSpec(forces=forces, thrust=thrust, jumps=jumps, wind=wind))
    assert kernel_supports(spec) is None
    (got,) = fly_batch([spec], record_every=3)
    assert_agree(got, run(spec))
    assert got.iae != run(replace(spec, disturbance=DisturbanceSpec())).iae          # the disturbances act
    for more in (DisturbanceSpec(forces=forces + forces[:1]), DisturbanceSpec(thrust=thrust + thrust[:1]),
                 DisturbanceSpec(jumps=jumps + jumps[:1])):
        assert "events" in kernel_supports(replace(spec, disturbance=more))
    longer = Reference(schedule.segments + ((3.0, Setpoint(z=2.0)),))
    assert "segments" in kernel_supports(replace(spec, reference=longer))
