"""End-to-end: a user's controller (``examples/my_controller.py``) loaded by the real flight-controller
process, flown in lockstep and by a ground station through the autopilot, identical to the in-process run,
and refused with a reason when it cannot be loaded. Instances: free ones, chosen by the fixtures; every wait bounded."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from firmware_model.reference import parse_reference
from hexlink.flight.closed_loop import RunSpec, run
from hexlink.gcs.client import Vehicle
from hexlink.sitl.processes import LaunchError
from tests.e2e.conftest import assert_flown_as_in_process, gcs_udp, run_cli

ROOT = Path(__file__).resolve().parents[2]
SPEC = "examples.my_controller:CascadedPD"
# the flight controller must be able to import the user's package: here from the repository root
ENV = {"PYTHONPATH": str(ROOT)}


def test_the_example_flies_to_5_m_in_lockstep_bit_for_bit_as_in_process(fly_pair):
    flight = fly_pair(controller=SPEC, reference="z=5", duration=5.0, env=ENV)
    ref = run(RunSpec(controller=SPEC, preset="default", fidelity="rigid_body", rate_hz=400.0, substeps=2,
                      duration_s=5.0, wire=True, reference=parse_reference("z=5"), record_every=1))
    states = flight.states
    assert states.shape == (4001, 13)
    assert_flown_as_in_process(flight, ref)
    z = states[:, 3]
    assert abs(z[-1] - 5.0) < 0.05 and z.max() < 5.1                  # there, without a large overshoot
    s = flight.summary
    assert s["fc"]["controller"] == SPEC and s["fc"]["ticks"] == 2000 and s["frames_lost"] == 0


@pytest.mark.slow
def test_a_ground_station_flies_the_plug_in_through_the_autopilot_and_hx_ctrl_stays(start_pair):
    pair = start_pair(controller=SPEC, speedup=5.0, env=ENV)
    ready = [line for line in pair.children["fc"].lines if "ready:" in line]
    assert ready and SPEC in ready[0], ready
    v = Vehicle(gcs_udp(pair.opts.instance))
    try:
        v.wait(lambda v: v.prearm_ok and "GLOBAL_POSITION_INT" in v.latest, 20, "pre-arm ok")
        assert v.set_mode("GUIDED") == 0 and v.arm() == 0 and v.takeoff(5.0) == 0
        v.wait(lambda v: v.altitude_m > 4.85, 30, "5 m")
        v.pump(1.0)
        assert abs(v.altitude_m - 5.0) < 0.2
        assert v.param_set("HX_CTRL", 1) == 0                       # refused: the echo keeps the old value
        v.wait(lambda v: any("HX_CTRL off: plug-in controller" in t for t in v.statustexts), 5, "the refusal")
        assert v.set_mode("LAND") == 0
        v.wait(lambda v: not v.armed, 60, "landed and disarmed")
    finally:
        v.close()
    pair.stop()
    assert pair.flight().summary["fc"]["controller"] == SPEC


def test_the_launcher_refuses_a_controller_it_cannot_import(start_pair):
    with pytest.raises(LaunchError, match="cannot import 'nosuch_pkg.ctrl'"):
        start_pair(controller="nosuch_pkg.ctrl:Controller")


@pytest.mark.parametrize("command, spec, why", [
    ("sitl", "examples.my_controller:Nope", "module 'examples.my_controller' has no 'Nope'"),
    ("fc", "examples.my_controller:clamp", "'clamp' is a function, not a class"),
    ("fc", "examples.my_controller:MAX_CLIMB_MPS", "'MAX_CLIMB_MPS' is a float, not a class"),
    ("sitl", "examples.my_controller", "--controller must be one of"),
])
def test_the_command_line_refuses_with_a_reason_and_a_non_zero_exit(command, spec, why, free_instance):
    proc = run_cli([command, "--instance", str(free_instance()), "--controller", spec], env={**os.environ, **ENV})
    try:
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode != 0 and why in out + err, (proc.returncode, out, err)
    assert "ready" not in out
