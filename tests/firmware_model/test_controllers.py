"""SMC and PID: closed-loop behaviour (continuous, as the paper) and the control laws themselves."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from firmware_model.airframe import load_fc_airframe
from firmware_model.control.controllers import PidController, Setpoint, SlidingModeController
from firmware_model.control.gains import PidAxis, PidGains, load_preset
from hexlink.flight.closed_loop import PAPER_STEP, RunSpec, run
from hexlink.link.state import EulerState

FIVE_DEG = math.pi / 36
M, G = 1.83, 9.8
ZERO_MEAS = EulerState(*([0.0] * 12))


@pytest.fixture(scope="module")
def smc_run():
    return run(RunSpec(controller="smc", duration_s=12.0))


@pytest.fixture(scope="module")
def paper():
    return load_preset("paper")


# --- SMC, closed loop --------------------------------------------------------------------------------

def test_smc_reaches_step_without_steady_state_error(smc_run):
    r = smc_run
    assert r.mode == "continuous"
    assert r.t[-1] == pytest.approx(12.0)
    assert len(r.t) == 12001
    assert r.lifted_off
    z, roll, pitch, yaw = r.y[-1, :4]
    assert abs(z - 5.0) < 1e-3
    assert abs(roll - FIVE_DEG) < 1e-4
    assert abs(pitch - FIVE_DEG) < 1e-4
    assert abs(yaw - FIVE_DEG) < 1e-4
    # no overshoot in z: on the sliding surface the error decays monotonically
    assert r.y[:, 0].max() <= 5.0 + 1e-6


def _log_slope(t, e, t0, t1):
    sel = (t >= t0) & (t <= t1)
    assert sel.sum() > 50
    assert (e[sel] > 0).all()
    return np.polyfit(t[sel], np.log(e[sel]), 1)[0]


def test_smc_sliding_phase_decays_at_lambda(smc_run):
    """On s = e_dot + lambda e = 0 the error follows e(t0) exp(-lambda (t - t0)) (Table 2's lambdas)."""
    t, y = smc_run.t, smc_run.y
    assert _log_slope(t, 5.0 - y[:, 0], 3.0, 6.0) == pytest.approx(-1.5, rel=0.02)
    # roll and pitch (lambda 30) are on the surface after ~0.1 s; the error is below 1e-8 by 0.5 s
    assert _log_slope(t, FIVE_DEG - y[:, 1], 0.1, 0.3) == pytest.approx(-30.0, rel=0.02)
    assert _log_slope(t, FIVE_DEG - y[:, 2], 0.1, 0.3) == pytest.approx(-30.0, rel=0.02)
    # yaw (lambda 5): the error is negative (the vehicle approaches 5 deg from below)
    assert _log_slope(t, FIVE_DEG - y[:, 3], 0.5, 2.0) == pytest.approx(-5.0, rel=0.02)


def test_smc_first_command(smc_run):
    """At t = 0 (at rest, s_z = lambda e = 7.5): U1 = m g + k_D s / (|s| + delta)."""
    s = 1.5 * 5.0
    assert smc_run.u[0, 0] == pytest.approx(M * G + 60.0 * s / (s + 0.25), rel=1e-12)


def test_smc_flies_the_rigid_body_plant_continuous():
    """Model error test: quaternion plant with motor lag and drag, same continuous SMC."""
    r = run(RunSpec(controller="smc", fidelity="rigid_body", duration_s=6.0))
    assert r.lifted_off
    assert abs(r.y[-1, 0] - 5.0) < 5e-3
    np.testing.assert_allclose(r.y[-1, 1:4], [FIVE_DEG] * 3, atol=1e-5)
    assert (r.y[:, 0] >= 0.0).all()  # ground contact: never below z = 0
    assert all(v > 0 and math.isfinite(v) for v in r.iae.values())


# --- SMC, control law --------------------------------------------------------------------------------

def test_smc_u_d_saturates_at_k_d(paper):
    """With zero rates, u_eq is zero for roll/pitch/yaw, so U2..U4 are u_D = k_D s / (|s| + delta) alone."""
    v = load_fc_airframe()
    smc = SlidingModeController(paper.smc, v)
    for sign in (1.0, -1.0):
        sp = Setpoint(z=0.0, roll=sign * 1e4, pitch=sign * 1e4, yaw=0.0)
        u = smc.output([], ZERO_MEAS, sp)
        assert sign * u[1] == pytest.approx(30.0, rel=1e-5)
        assert sign * u[2] == pytest.approx(30.0, rel=1e-5)
        assert abs(u[1]) < 30.0 and abs(u[2]) < 30.0
    # exact value inside the boundary layer: s = 30 * 0.2 / 30 = 0.2 = delta -> u_D = k_D / 2
    u = smc.output([], ZERO_MEAS, Setpoint(roll=0.2 / 30.0))
    assert u[1] == pytest.approx(15.0, rel=1e-12)
    # z: huge error -> U1 = m g + k_D (saturated); huge negative -> m g - k_D
    assert smc.output([], ZERO_MEAS, Setpoint(z=1e6))[0] == pytest.approx(M * G + 60.0, rel=1e-6)
    assert smc.output([], ZERO_MEAS, Setpoint(z=-1e6))[0] == pytest.approx(M * G - 60.0, rel=1e-6)
    for s_val in np.linspace(-1e3, 1e3, 41):
        u = smc.output([], ZERO_MEAS, Setpoint(yaw=0.0, yaw_rate=float(s_val)))
        assert abs(u[3] - 5.0 * s_val * 0.0432) <= 5.0 + 1e-9  # |u_D| <= k_D on top of u_eq


def test_smc_equivalent_control_terms(paper):
    """u_eq of eqs (27)-(30) with rates and the rotor omega (corrections 3 and 6)."""
    v = load_fc_airframe()
    smc = SlidingModeController(paper.smc, v)
    ix, iy, iz, l, jr = 0.0216, 0.0216, 0.0432, 0.30, 3.357e-5
    meas = EulerState(0, 0, 2.0, 0, 0, 0.5, 0.1, -0.05, 0.3, 0.2, -0.4, 0.7)
    w = 123.0
    sp = Setpoint(z=2.0 + 0.5 / 1.5, roll=0.1 + 0.2 / 30, pitch=-0.05 - 0.4 / 30, yaw=0.3 + 0.7 / 5)
    s = smc.sliding_variables(meas, sp)
    np.testing.assert_allclose(s, 0.0, atol=1e-12)  # on every surface: u_D = 0, U = u_eq
    u = smc.output([], meas, sp, rotor_omega=w)
    dphi, dtheta, dpsi = 0.2, -0.4, 0.7
    u1 = (G + 1.5 * (-0.5)) * M / (math.cos(0.1) * math.cos(-0.05))
    u2 = (-(jr / ix) * dtheta * w - dtheta * dpsi * (iy - iz) / ix + 30 * (-dphi)) * ix / l
    u3 = ((jr / iy) * dphi * w - dphi * dpsi * (iz - ix) / iy + 30 * (-dtheta)) * iy / l
    u4 = (-dphi * dtheta * (ix - iy) / iz + 5 * (-dpsi)) * iz
    np.testing.assert_allclose(u, (u1, u2, u3, u4), rtol=1e-12, atol=1e-12)


def test_smc_yaw_error_wraps(paper):
    smc = SlidingModeController(paper.smc, load_fc_airframe())
    meas = list(ZERO_MEAS)
    meas[8] = -math.pi + 0.01
    sp = Setpoint(yaw=math.pi - 0.01)
    s = smc.sliding_variables(EulerState(*meas), sp)[3]
    assert s == pytest.approx(5.0 * -0.02, abs=1e-12)  # the short way: -0.02 rad, not 2 pi - 0.02
    u4 = smc.output([], EulerState(*meas), sp)[3]
    assert u4 == pytest.approx(5.0 * s / (abs(s) + 0.2), rel=1e-9)
    # and the PID error too
    e = PidController.errors(EulerState(*meas), sp)
    assert e[3] == pytest.approx(-0.02, abs=1e-12)
    meas[8] = math.pi - 0.01
    assert PidController.errors(EulerState(*meas), Setpoint(yaw=-math.pi + 0.01))[3] == pytest.approx(0.02, abs=1e-12)


# --- PID, closed loop --------------------------------------------------------------------------------

def test_pid_without_feedforward_keeps_m_g_over_kp():
    """Ideal actuator, no feed-forward: Kp e + Ki int(e) = m g / (c_phi c_theta) at rest, Kp = 50.

    With Ki = 0.02 the integral only removes ~1 % of the offset by 20 s; the exact expected value
    uses the integral of the recorded error.
    """
    r = run(RunSpec(controller="pid", feedforward=False, ideal_actuator=True, duration_s=20.0))
    e = 5.0 - r.y[:, 0]
    e_end = e[-1]
    assert e_end == pytest.approx(M * G / 50.0, rel=0.05)
    integral = np.trapezoid(e, r.t)
    c = math.cos(r.y[-1, 1]) * math.cos(r.y[-1, 2])
    assert e_end == pytest.approx((M * G / c - 0.02 * integral) / 50.0, rel=1e-3)
    # the error is settled (not a snapshot of an oscillation)
    assert np.ptp(e[r.t >= 19.0]) < 1e-3
    # derivative kick: U1(0) = Kp 5 + Kd N 5 = 250 + 3750
    assert r.u[0, 0] == pytest.approx(4000.0, rel=1e-12)


def test_pid_derivative_kick(paper):
    pid = PidController(paper.pid, load_fc_airframe())
    u = pid.output(pid.state, ZERO_MEAS, PAPER_STEP)
    assert u[0] == pytest.approx(50 * 5 + 5 * 150 * 5, rel=1e-12)
    assert u[0] == pytest.approx(4000.0, rel=1e-12)
    assert u[1] == pytest.approx((50 + 5 * 150) * FIVE_DEG, rel=1e-12)
    assert u[2] == pytest.approx((2.35 + 1.45 * 39.86) * FIVE_DEG, rel=1e-12)
    assert u[3] == pytest.approx((50 + 5 * 100) * FIVE_DEG, rel=1e-12)
    ff = PidController(replace(paper.pid, hover_feedforward=True), load_fc_airframe())
    assert ff.name == "pid_ff"
    assert ff.output(ff.state, ZERO_MEAS, PAPER_STEP)[0] == pytest.approx(4000.0 + M * G, rel=1e-12)


def test_pid_update_agrees_with_derivative(paper):
    pid = PidController(paper.pid, load_fc_airframe())
    xc = [0.3, 1.0, -0.02, 0.01, 0.05, -0.04, 0.1, 0.02]
    pid.state = list(xc)
    meas = EulerState(0, 0, 4.2, 0, 0, 0.3, 0.08, 0.06, 0.1, 0.0, 0.0, 0.0)
    sp = PAPER_STEP
    u_cont = pid.output(list(xc), meas, sp)
    d = pid.derivative(list(xc), meas, sp)
    dt = 1e-5
    u = pid.update(meas, sp, dt)
    np.testing.assert_allclose(u, u_cont, rtol=1e-12)  # the output uses the state before the update
    euler = np.array(xc) + dt * np.array(d)
    delta_true = np.array(pid.state) - np.array(xc)
    delta_euler = euler - np.array(xc)
    assert np.abs(delta_euler).max() > 0
    # integral: exact; filter: ZOH vs Euler differ by a relative N dt / 2 <= 7.5e-4
    np.testing.assert_allclose(delta_true, delta_euler, rtol=1e-3, atol=1e-15)
    np.testing.assert_allclose(delta_true[0::2], delta_euler[0::2], rtol=1e-12)


def _anti_windup_gains(paper_pid):
    z = PidAxis(kp=50.0, ki=1.0, kd=5.0, n=150.0, output_min=0.0, output_max=40.0)
    return replace(paper_pid, z=z, anti_windup=True)


def test_pid_anti_windup_stops_integration_when_saturated(paper):
    pid = PidController(_anti_windup_gains(paper.pid), load_fc_airframe())
    sp = Setpoint(z=5.0)
    xc = [0.0] * 8
    xc[1] = 5.0  # filter state at the error: no derivative term
    # saturated high with a positive error: no integration, output clipped
    assert pid.derivative(list(xc), ZERO_MEAS, sp)[0] == 0.0
    assert pid.output(list(xc), ZERO_MEAS, sp)[0] == 40.0
    pid.state = list(xc)
    for _ in range(100):
        pid.update(ZERO_MEAS, sp, 1e-3)
    assert pid.state[0] == 0.0
    # error in the unwinding direction while saturated: integrates
    xc_big = list(xc)
    xc_big[0] = 1000.0
    xc_big[1] = -0.5
    assert pid.derivative(xc_big, ZERO_MEAS, Setpoint(z=-0.5))[0] == pytest.approx(-0.5)
    # not saturated: integrates the error
    meas = list(ZERO_MEAS)
    meas[2] = 4.9  # e = 0.1 -> 50 * 0.1 = 5 N < 40 N
    xc_small = list(xc)
    xc_small[1] = 0.1
    assert pid.derivative(xc_small, EulerState(*meas), sp)[0] == pytest.approx(0.1)
    # the same gains without anti-windup always integrate
    plain = PidController(replace(_anti_windup_gains(paper.pid), anti_windup=False), load_fc_airframe())
    assert plain.derivative(list(xc), ZERO_MEAS, sp)[0] == pytest.approx(5.0)
    assert plain.output(list(xc), ZERO_MEAS, sp)[0] == pytest.approx(250.0)


def test_pid_anti_windup_low_limit(paper):
    pid = PidController(_anti_windup_gains(paper.pid), load_fc_airframe())
    xc = [0.0] * 8
    xc[1] = -2.0
    sp = Setpoint(z=-2.0)  # e = -2: raw U1 = -100 below output_min 0
    assert pid.output(xc, ZERO_MEAS, sp)[0] == 0.0
    assert pid.derivative(xc, ZERO_MEAS, sp)[0] == 0.0


def test_paper_pid_has_no_limits(paper):
    g: PidGains = paper.pid
    assert not g.anti_windup and not g.hover_feedforward
    assert (g.z.kp, g.z.ki, g.z.kd, g.z.n) == (50.0, 0.02, 5.0, 150.0)
    assert (g.pitch.kp, g.pitch.ki, g.pitch.kd, g.pitch.n) == (2.35, 0.35, 1.45, 39.86)
    assert (g.yaw.kp, g.yaw.ki, g.yaw.kd, g.yaw.n) == (50.0, 0.02, 5.0, 100.0)
    s = paper.smc
    assert [(a.lam, a.k_d, a.delta) for a in (s.z, s.roll, s.pitch, s.yaw)] == [
        (1.5, 60.0, 0.25), (30.0, 30.0, 0.2), (30.0, 30.0, 0.2), (5.0, 5.0, 0.2)]
