"""The two plants: hover equilibrium, free fall, ground contact and small-angle agreement."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim.disturbances import NO_DISTURBANCE
from sim.params import Drag, load_vehicle
from sim.plants import PaperPlant, RigidBodyPlant, make_plant
from sim.simulator import Simulator
from tests.states import moved

G = 9.8


def no_drag(v=None):
    v = v or load_vehicle()
    return dataclasses.replace(v, drag=Drag((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))


def no_lag(v):
    return dataclasses.replace(v, rotors=dataclasses.replace(v.rotors, motor_time_constant_s=0.0))


def _dist(_t):
    return NO_DISTURBANCE


def test_make_plant():
    v = load_vehicle()
    assert isinstance(make_plant("paper", v), PaperPlant)
    assert isinstance(make_plant("rigid_body", v), RigidBodyPlant)
    with pytest.raises(ValueError):
        make_plant("lumped", v)


# --- hover -----------------------------------------------------------------------------------------

def test_hover_equilibrium_paper():
    v = load_vehicle()
    plant = PaperPlant(v)
    w2 = [v.hover_omega_radps**2] * 6
    x = list(plant.initial_state())
    x[2] = 1.0
    d = plant.derivative(x, plant.command(w2), NO_DISTURBANCE)
    assert max(abs(c) for c in d) < 1e-9
    # and a 1 % excess of thrust gives exactly 1 % of g upwards (eq 4)
    d = plant.derivative(x, plant.command([1.01 * c for c in w2]), NO_DISTURBANCE)
    assert d[5] == pytest.approx(0.01 * G, rel=1e-9)


def test_hover_equilibrium_rigid_body():
    v = load_vehicle()  # with drag and motor lag: at rest and at the commanded speed neither acts
    plant = RigidBodyPlant(v)
    w = v.hover_omega_radps
    x = list(plant.initial_state())
    x[2] = 1.0
    x[13:19] = [w] * 6
    d = plant.derivative(x, plant.command([w * w] * 6), NO_DISTURBANCE)
    assert len(d) == 19
    assert max(abs(c) for c in d) < 1e-9
    # a step of the state keeps it there
    x1 = plant.step(list(x), plant.command([w * w] * 6), 0.0, 1e-3, _dist)
    np.testing.assert_allclose(x1, x, atol=1e-12)


# --- free fall -------------------------------------------------------------------------------------

@pytest.mark.parametrize("fidelity", ["paper", "rigid_body"])
def test_free_fall(fidelity):
    sim = Simulator(no_drag(), fidelity, physics_dt=1e-3)
    sim.x = moved(sim.x, 2, 10.0)
    sim.set_command([0.0] * 6)
    sim.advance(1000)
    assert sim.t == pytest.approx(1.0)
    assert sim.x[2] == pytest.approx(10.0 - G / 2, abs=1e-6)
    assert sim.x[5] == pytest.approx(-G, abs=1e-6)
    frame = sim.true_frame()
    assert max(abs(c) for c in frame[6:]) < 1e-12
    assert abs(frame[0]) < 1e-12 and abs(frame[1]) < 1e-12


def test_free_fall_with_drag_is_slower():
    """Sanity of the drag model: 0.25 N s/m on 1.83 kg; v(1) = -g tau (1 - exp(-1/tau)), tau = m / k."""
    sim = Simulator(load_vehicle(), "rigid_body", physics_dt=1e-3)
    sim.x = moved(sim.x, 2, 10.0)
    sim.advance(1000)
    tau = 1.83 / 0.25
    assert sim.x[5] == pytest.approx(-G * tau * (1.0 - math.exp(-1.0 / tau)), rel=1e-9)


# --- ground ----------------------------------------------------------------------------------------

def test_rigid_body_rests_on_ground():
    sim = Simulator(load_vehicle(), "rigid_body", physics_dt=1e-3)
    zs = []
    for _ in range(3000):
        sim.advance(1)
        zs.append(sim.x[2])
    zs = np.array(zs)
    assert (zs >= 0.0).all()
    assert np.abs(zs).max() < 1e-9
    assert max(abs(c) for c in sim.x[3:6]) < 1e-9
    assert max(abs(c) for c in sim.x[10:13]) < 1e-9
    roll, pitch, _ = sim.true_frame()[6:9]
    assert abs(roll) < 1e-9 and abs(pitch) < 1e-9


def test_rigid_body_lands_without_bounce():
    sim = Simulator(load_vehicle(), "rigid_body", physics_dt=1e-3)
    sim.x = moved(sim.x, 2, 0.5)
    zs, vzs = [], []
    for _ in range(2000):
        sim.advance(1)
        zs.append(sim.x[2])
        vzs.append(sim.x[5])
    zs, vzs = np.array(zs), np.array(vzs)
    assert (zs >= 0.0).all()
    touch = int(np.argmax(zs <= 0.0))
    assert zs[touch] == 0.0 and touch > 0
    # it fell for about sqrt(2 h / g) = 0.32 s (a little longer with drag)
    assert 0.3 < (touch + 1) * 1e-3 < 0.35
    assert zs[touch:].max() == 0.0          # never rises again
    assert (vzs[touch:] >= 0.0).all() and np.abs(vzs[touch:]).max() == 0.0
    assert sim.x[2] == 0.0 and sim.x[5] == 0.0


def test_paper_plant_penalty_ground_holds():
    """Penalty ground with omega_g = 50: settles at z = -g / omega_g^2 = -3.9 mm (sinking < 1 cm)."""
    sim = Simulator(load_vehicle(), "paper", physics_dt=1e-3)
    zmin = 0.0
    for _ in range(3000):
        sim.advance(1)
        zmin = min(zmin, sim.x[2])
    assert zmin > -0.01
    assert sim.x[2] == pytest.approx(-G / 50.0**2, abs=1e-5)
    assert abs(sim.x[5]) < 1e-6


def test_paper_plant_ground_inactive_above_zero():
    v = load_vehicle()
    plant = PaperPlant(v)
    x = list(plant.initial_state())
    x[2] = 1e-6
    x[5] = -3.0
    assert plant.derivative(x, plant.command([0.0] * 6), NO_DISTURBANCE)[5] == pytest.approx(-G, rel=1e-12)


# --- agreement of the two fidelities ---------------------------------------------------------------

def test_rigid_body_and_paper_agree_for_small_angles():
    v = no_lag(no_drag())
    h2 = v.hover_omega_radps**2
    w2 = [h2 * (1.0 + d) for d in (0.0, 0.002, 0.001, -0.001, -0.002, 0.0005)]
    pp, rb = PaperPlant(v), RigidBodyPlant(v)
    xp = list(pp.initial_state())
    xp[2] = 1.0
    xr = list(rb.initial_state())
    xr[2] = 1.0
    xr[13:19] = [math.sqrt(c) for c in w2]
    up, ur = pp.command(w2), rb.command(w2)
    traj_p, traj_r = [], []
    for k in range(500):
        xp = pp.step(xp, up, k * 1e-3, 1e-3, _dist)
        xr = rb.step(xr, ur, k * 1e-3, 1e-3, _dist)
        traj_p.append(pp.euler_state(xp))
        traj_r.append(rb.euler_state(xr))
    sp, sr = np.array(traj_p), np.array(traj_r)
    angles_p, angles_r = sp[:, 6:9], sr[:, 6:9]
    scale = np.abs(angles_p).max()
    assert scale > 0.01  # the test has motion to compare
    assert np.abs(angles_p - angles_r).max() < 0.05 * scale
    rate_scale = np.abs(sp[:, 9:12]).max()
    assert np.abs(sp[:, 9:12] - sr[:, 9:12]).max() < 0.05 * rate_scale
    # every angle moves the same way in both plants
    assert (np.sign(angles_p[-1]) == np.sign(angles_r[-1])).all()
    np.testing.assert_allclose(sp[:, 2], sr[:, 2], atol=1e-6)
    pos_scale = np.abs(sp[:, :2]).max()
    assert np.abs(sp[:, :2] - sr[:, :2]).max() < 0.05 * pos_scale


def test_rigid_body_roll_torque_direction():
    """Positive U2 (rotors 2, 3 on the left faster) rolls right-side down: positive roll (FLU, x forward)."""
    v = no_lag(no_drag())
    rb = RigidBodyPlant(v)
    h2 = v.hover_omega_radps**2
    w2 = [h2, 1.01 * h2, 1.01 * h2, h2, h2, h2]
    x = list(rb.initial_state())
    x[2] = 1.0
    x[13:19] = [math.sqrt(c) for c in w2]
    d = rb.derivative(x, rb.command(w2), NO_DISTURBANCE)
    assert d[10] > 0 and abs(d[11]) < 1e-9 * d[10] + 1e-9
    expected = v.rotors.arm_length_m * math.sqrt(3) / 2 * v.rotors.thrust_coeff * 0.02 * h2 / v.body.ixx_kgm2
    assert d[10] == pytest.approx(expected, rel=1e-9)


def test_motor_lag_exact_first_order():
    """rigid_body: rotor speed w(t) = c + (w0 - c) exp(-t / tau) exactly at step ends."""
    v = load_vehicle()
    rb = RigidBodyPlant(v)
    x = list(rb.initial_state())
    x[2] = 50.0
    c = rb.command([1000.0**2] * 6)
    for k in range(10):
        x = rb.step(x, c, k * 1e-3, 1e-3, _dist)
    tau = v.rotors.motor_time_constant_s
    np.testing.assert_allclose(x[13:19], [1000.0 * (1 - math.exp(-0.01 / tau))] * 6, rtol=1e-12)


def test_rigid_body_command_limits():
    v = load_vehicle()
    rb = RigidBodyPlant(v)
    assert rb.command([-1.0, 0.0, 4.0e6, 1.0e6, 9.0e6, 100.0]) == pytest.approx(
        (0.0, 0.0, 1500.0, 1000.0, 1500.0, 10.0))


# --- the equations themselves ------------------------------------------------------------------------

def _paper_eqs(x, u, dist, v):
    """docs/paper.md section 2, written out independently of sim.plants (z > 0: no ground)."""
    _, _, _, vx, vy, vz, phi, th, psi, dphi, dth, dpsi = x
    u1, u2, u3, u4, w = u
    fx, fy, fz, tx, ty, tz, scale = dist[:7]
    m, g = v.body.mass_kg, v.body.gravity_mps2
    ix, iy, iz = v.body.ixx_kgm2, v.body.iyy_kgm2, v.body.izz_kgm2
    l, jr = v.rotors.arm_length_m, v.rotors.rotor_inertia_kgm2
    u1 = u1 * scale
    c, s = math.cos, math.sin
    return [
        vx, vy, vz,
        (c(phi) * s(th) * c(psi) + s(phi) * s(psi)) * u1 / m + fx / m,
        (c(phi) * s(th) * s(psi) - s(phi) * c(psi)) * u1 / m + fy / m,
        -g + c(phi) * c(th) * u1 / m + fz / m,
        dphi, dth, dpsi,
        dth * dpsi * (iy - iz) / ix + (jr / ix) * dth * w + (l / ix) * u2 + tx / ix,
        dphi * dpsi * (iz - ix) / iy - (jr / iy) * dphi * w + (l / iy) * u3 + ty / iy,
        dphi * dth * (ix - iy) / iz + u4 / iz + tz / iz,
    ]


@pytest.mark.parametrize("seed", range(5))
def test_paper_derivative_is_corrected_eqs_2_to_7(seed):
    rng = np.random.default_rng(seed)
    v = load_vehicle().with_body(ixx_kgm2=0.02, iyy_kgm2=0.03, izz_kgm2=0.05)  # distinct: all terms count
    plant = PaperPlant(v)
    x = list(rng.uniform(-1.0, 1.0, 12))
    x[2] = 3.0
    x[9:12] = list(rng.uniform(-20.0, 20.0, 3))
    w2 = list(rng.uniform(0.5, 1.5, 6) * v.hover_omega_radps**2)
    u = plant.command(w2)
    dist = (*rng.uniform(-2.0, 2.0, 6), 0.7, 0.0, 0.0, 0.0)
    np.testing.assert_allclose(plant.derivative(x, u, dist), _paper_eqs(x, u, dist, v), rtol=1e-12, atol=1e-12)
    # the gyroscopic terms are present with their signs (docs/paper.md, correction 2): omega alone changes roll/pitch
    u_no_w = (*u[:4], 0.0)
    d1, d0 = plant.derivative(x, u, dist), plant.derivative(x, u_no_w, dist)
    jr = v.rotors.rotor_inertia_kgm2
    assert d1[9] - d0[9] == pytest.approx(jr / 0.02 * x[10] * u[4], rel=1e-6)
    assert d1[10] - d0[10] == pytest.approx(-jr / 0.03 * x[9] * u[4], rel=1e-6)


def test_rigid_body_rotational_dynamics_match_paper_when_level():
    """Level, no yaw rate: Euler-angle accelerations = body-rate derivatives, so both plants must agree,
    gyroscopic torque included (h_z = -Jr omega)."""
    v = no_lag(no_drag()).with_body(ixx_kgm2=0.02, iyy_kgm2=0.03, izz_kgm2=0.05)
    pp, rb = PaperPlant(v), RigidBodyPlant(v)
    w = [900.0, 1100.0, 950.0, 1080.0, 1010.0, 990.0]
    w2 = [c * c for c in w]
    xp = list(pp.initial_state())
    xp[2] = 3.0
    xp[9], xp[10] = 2.0, -3.0
    xr = list(rb.initial_state())
    xr[2] = 3.0
    xr[10], xr[11] = 2.0, -3.0
    xr[13:19] = w
    dp = pp.derivative(xp, pp.command(w2), NO_DISTURBANCE)
    dr = rb.derivative(xr, rb.command(w2), NO_DISTURBANCE)
    np.testing.assert_allclose(dr[10:13], dp[9:12], rtol=1e-9)
    np.testing.assert_allclose(dr[3:6], dp[3:6], rtol=1e-9, atol=1e-12)


def test_paper_disturbance_inputs():
    v = load_vehicle()
    plant = PaperPlant(v)
    x = list(plant.initial_state())
    x[2] = 5.0
    u = plant.command([v.hover_omega_radps**2] * 6)
    # F_z = -0.3 m g: z acceleration -0.3 g
    d = plant.derivative(x, u, (0.0, 0.0, -0.3 * 1.83 * G, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
    assert d[5] == pytest.approx(-0.3 * G, rel=1e-9)
    # thrust loss 0.7: -0.3 g as well
    d = plant.derivative(x, u, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.7, 0.0, 0.0, 0.0))
    assert d[5] == pytest.approx(-0.3 * G, rel=1e-9)
    # pi/180 N m torques about each axis
    tq = math.pi / 180
    d = plant.derivative(x, u, (0.0, 0.0, 0.0, tq, tq, tq, 1.0, 0.0, 0.0, 0.0))
    np.testing.assert_allclose(d[9:12], [tq / 0.0216, tq / 0.0216, tq / 0.0432], rtol=1e-9)
