"""The fixed-step RK4 against scipy's solve_ivp (DOP853, tight tolerances) as the oracle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from firmware_model.control.control_law import measurement_from_frame
from firmware_model.control.controllers import SlidingModeController
from firmware_model.control.gains import load_preset
from firmware_model.control.mixer import Mixer
from hexlink.flight.closed_loop import PAPER_STEP
from sim.disturbances import NO_DISTURBANCE
from sim.integrator import rk4_step
from sim.params import load_vehicle
from sim.plants import PaperPlant, RigidBodyPlant


def test_rk4_fourth_order_on_linear_ode():
    """x' = A x (a damped oscillator): global error drops by ~16 when h halves, and matches expm."""
    a = np.array([[0.0, 1.0], [-4.0, -0.4]])

    def f(_t, x):
        return list(a @ np.asarray(x))

    w, v = np.linalg.eig(a)
    exact = (v @ np.diag(np.exp(w * 2.0)) @ np.linalg.inv(v) @ np.array([1.0, 0.0])).real
    errors = []
    for n in (50, 100, 200):
        x = [1.0, 0.0]
        h = 2.0 / n
        for k in range(n):
            x = rk4_step(f, k * h, x, h)
        errors.append(np.abs(np.array(x) - exact).max())
    assert errors[-1] < 1e-6
    for e1, e2 in zip(errors, errors[1:]):
        assert 12.0 < e1 / e2 < 20.0


def test_rk4_uses_time_argument():
    # x' = cos t, x(0) = 0 -> sin t
    x = [0.0]
    h = 1e-2
    for k in range(100):
        x = rk4_step(lambda t, _x: [math.cos(t)], k * h, x, h)
    assert x[0] == pytest.approx(math.sin(1.0), abs=1e-10)


def test_rk4_closed_loop_smc_matches_solve_ivp():
    """Paper plant + continuous SMC (Table 2) from rest, paper step reference, 2 s."""
    v = load_vehicle()
    plant = PaperPlant(v)
    mixer = Mixer(v.rotors)
    smc = SlidingModeController(load_preset("paper").smc, v)
    ref = PAPER_STEP

    def f(_t, x):
        x = list(x)
        u = smc.output([], measurement_from_frame(plant.sensor_frame(x)), ref)
        return plant.derivative(x, plant.command(mixer.rotor_speed_sq(*u)), NO_DISTURBANCE)

    x0 = [0.0] * 12
    sol = solve_ivp(f, (0.0, 2.0), x0, method="DOP853", rtol=1e-10, atol=1e-12)
    assert sol.success
    oracle = sol.y[:, -1]
    x = list(x0)
    h = 1e-3
    for k in range(2000):
        x = rk4_step(f, k * h, x, h)
    # the run went somewhere: z rose by metres, the angles reached 5 degrees
    assert oracle[2] > 3.0
    assert oracle[6:9] == pytest.approx([math.pi / 36] * 3, abs=1e-3)
    assert abs(x[2] - oracle[2]) < 1e-4
    np.testing.assert_allclose(x[6:9], oracle[6:9], atol=1e-5)
    np.testing.assert_allclose(x[9:12], oracle[9:12], atol=1e-4)


def test_rigid_body_step_matches_solve_ivp_of_derivative():
    """Exact-motor RK4 step vs the 19-state ODE, constant command with motor lag, 1 s."""
    v = load_vehicle()
    rb = RigidBodyPlant(v)
    h2 = v.hover_omega_radps**2
    u = rb.command([h2 * (1.0 + d) for d in (0.05, 0.03, -0.02, -0.04, 0.01, 0.0)])
    x0 = list(rb.initial_state())
    x0[2] = 5.0
    x0[3] = 1.0
    x0[13:19] = [0.9 * v.hover_omega_radps] * 6

    def dist(_t):
        return NO_DISTURBANCE

    x = list(x0)
    for k in range(1000):
        x = rb.step(x, u, k * 1e-3, 1e-3, dist)
    sol = solve_ivp(lambda _t, y: rb.derivative(list(y), u, NO_DISTURBANCE), (0.0, 1.0), x0,
                    method="DOP853", rtol=1e-10, atol=1e-12)
    assert sol.success
    oracle = sol.y[:, -1]
    assert oracle[2] > 0.5  # stayed in the air (no ground contact in the comparison)
    assert np.abs(oracle[10:13]).max() > 0.5  # and rotated substantially
    np.testing.assert_allclose(x[:13], oracle[:13], atol=1e-5)
    np.testing.assert_allclose(x[13:19], oracle[13:19], rtol=1e-7)
    assert math.fsum(c * c for c in x[6:10]) == pytest.approx(1.0, abs=1e-12)
