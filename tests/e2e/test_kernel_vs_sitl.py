"""The batch kernel against a lockstep SITL flight of the same scenario: the two real processes on real UDP
sockets fly the paper's steps; the kernel flies the same vehicle, gains and rates in floats. They differ only by
what the link quantises (float32 message fields, whole-microsecond PWMs), measured 9e-5 m in z and 0.002 rad at
most over 4 s; the in-process wire mode, which quantises as the link does, equals the SITL bit for bit. Instances
158 and 159; every wait bounded."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from firmware_model.reference import parse_reference
from hexlink.experiments.sitl_paper import _esc_ceiling
from hexlink.flight.closed_loop import RunSpec, run
from hexlink.flight.kernel import fly_batch
from sim.params import load_vehicle

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("controller", ["smc", "pid"])
def test_the_kernel_flies_the_lockstep_sitl_trajectory_to_the_links_quantisation(fly_pair, controller):
    flight = fly_pair(clock="lockstep", rate=400, physics_substeps=2, controller=controller,
                      preset="default", reference="paper", duration=4.0, plant="rigid_body")
    states = flight.states
    spec = RunSpec(controller=controller, preset="default", fidelity="rigid_body", rate_hz=400, substeps=2,
                   duration_s=4.0, reference=parse_reference("paper"), vehicle=_esc_ceiling(load_vehicle()),
                   record_every=1)
    kernel = fly_batch([spec], record_every=1)[0]
    assert len(states) == len(kernel.t) and np.array_equal(states[:, 0], kernel.t)
    sitl = states[:, [3, 7, 8, 9]]                     # z, roll, pitch, yaw
    diff = np.abs(kernel.y[:, :4] - sitl).max(axis=0)
    assert diff[0] < 1e-3 and max(diff[1:]) < 1e-2, diff
    for axis in ("z", "roll", "pitch", "yaw"):
        assert kernel.iae[axis] == pytest.approx(flight.iae[axis], rel=0.05)
    wire = run(replace(spec, wire=True))
    assert np.array_equal(wire.y[:, :4], sitl)         # the link's own quantisation: bit for bit
