"""The mixer: M of docs/paper.md section 2, its pseudoinverse, clipping and eq (12)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.airframe import load_fc_airframe
from firmware_model.control.mixer import Mixer
from hexlink.link.airframe import Rotors, allocation_matrix, gyro_omega
from sim.params import load_vehicle
from sim.plants import PaperPlant, RigidBodyPlant

B = 2.98e-6
D = B  # docs/paper.md, correction 7: d = b by default
R3 = math.sqrt(3.0) / 2.0

EXPECTED_M = np.array([
    [B, B, B, B, B, B],
    [0.0, R3 * B, R3 * B, 0.0, -R3 * B, -R3 * B],
    [B, B / 2, -B / 2, -B, -B / 2, B / 2],
    [-D, D, -D, D, -D, D],
])


@pytest.fixture(scope="module")
def mixer() -> Mixer:
    return Mixer(Rotors())


def test_matrix_is_the_papers_m(mixer):
    m = np.array(mixer.matrix)
    assert m.shape == (4, 6)
    np.testing.assert_allclose(m, EXPECTED_M, rtol=1e-12, atol=1e-12 * B)
    # exact zeros where M has zeros (rotors 1 and 4 on the x axis)
    assert m[1, 0] == 0.0 and m[1, 3] == 0.0


def test_matrix_uses_d_in_the_yaw_row():
    rotors = Rotors(yaw_drag_coeff=0.02 * B)
    m = np.array(allocation_matrix(rotors))
    np.testing.assert_allclose(m[3], 0.02 * B * np.array([-1, 1, -1, 1, -1, 1]), rtol=1e-12)
    np.testing.assert_allclose(m[:3], EXPECTED_M[:3], rtol=1e-12, atol=1e-12 * B)


def test_m_times_pinv_is_identity(mixer):
    m = np.array(mixer.matrix)
    p = np.array(mixer.pinv)
    assert p.shape == (6, 4)
    prod = m @ p
    np.testing.assert_allclose(prod, np.eye(4), atol=1e-9)


def test_pinv_is_scaled_transpose(mixer):
    """Orthogonal rows: M+ = M^T diag(1/6b^2, 1/3b^2, 1/3b^2, 1/6d^2)."""
    p = np.array(mixer.pinv)
    expected = EXPECTED_M.T @ np.diag([1 / (6 * B**2), 1 / (3 * B**2), 1 / (3 * B**2), 1 / (6 * D**2)])
    np.testing.assert_allclose(p, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())


def test_pinv_with_distinct_d():
    d = 0.03 * B
    mix = Mixer(Rotors(yaw_drag_coeff=d))
    m = np.array(mix.matrix)
    expected = m.T @ np.diag([1 / (6 * B**2), 1 / (3 * B**2), 1 / (3 * B**2), 1 / (6 * d**2)])
    np.testing.assert_allclose(np.array(mix.pinv), expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())


def test_hover_command_gives_equal_hover_speeds(mixer):
    v = load_fc_airframe()
    w2 = mixer.rotor_speed_sq(v.body.mass_kg * v.body.gravity_mps2, 0.0, 0.0, 0.0)
    np.testing.assert_allclose(w2, [v.hover_omega_radps**2] * 6, rtol=1e-12)


def test_clipping_at_zero(mixer):
    u1 = 17.934
    unclipped = np.array(mixer.pinv) @ np.array([u1, -200.0, 0.0, 0.0])
    assert (unclipped < 0).any()  # the command is infeasible
    w2 = mixer.rotor_speed_sq(u1, -200.0, 0.0, 0.0)
    assert min(w2) == 0.0
    assert all(v >= 0.0 for v in w2)
    # entries that were positive are untouched
    for raw, out in zip(unclipped, w2):
        if raw > 0:
            assert out == pytest.approx(raw, rel=1e-12)
        else:
            assert out == 0.0
    # negative U2 is a negative roll: the left rotors (2, 3) are the ones switched off
    assert w2[1] == 0.0 and w2[2] == 0.0 and w2[4] > 0 and w2[5] > 0


def test_ideal_mixer_does_not_clip():
    mix = Mixer(Rotors(), clip_low=False)
    w2 = mix.rotor_speed_sq(17.934, -200.0, 0.0, 0.0)
    assert min(w2) < 0.0
    np.testing.assert_allclose(mix.wrench(w2), (17.934, -200.0, 0.0, 0.0), rtol=1e-9, atol=1e-9)


def test_clipping_at_omega_max():
    wmax = 1500.0
    mix = Mixer(Rotors(), omega_max_radps=wmax)
    w2 = mix.rotor_speed_sq(1000.0, 5.0, 0.0, 0.0)  # far beyond 6 b wmax^2 = 40 N
    assert max(w2) == pytest.approx(wmax**2, rel=1e-12)
    assert all(0.0 <= v <= wmax**2 for v in w2)
    # without a limit the same command goes beyond omega_max
    free = Mixer(Rotors()).rotor_speed_sq(1000.0, 5.0, 0.0, 0.0)
    assert min(free) > wmax**2


def test_wrench_is_m_times_omega_sq(mixer):
    w2 = [1.0e6, 1.1e6, 0.9e6, 1.05e6, 0.95e6, 1.02e6]
    np.testing.assert_allclose(mixer.wrench(w2), EXPECTED_M @ np.array(w2), rtol=1e-12, atol=1e-12)


def test_gyro_omega_eq_12():
    """omega = -w1 + w2 - w3 + w4 - w5 + w6."""
    w = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    expected = -1.0 + 2.0 - 3.0 + 4.0 - 5.0 + 6.0
    assert expected == 3.0
    mixer = Mixer(Rotors())
    assert mixer.gyro_omega([x * x for x in w]) == pytest.approx(expected, rel=1e-12)
    assert gyro_omega(Rotors(), w) == pytest.approx(expected, rel=1e-12)
    w_b = [10.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    assert mixer.gyro_omega([x * x for x in w_b]) == pytest.approx(-10.0)
    w_c = [0.0, 10.0, 0.0, 0.0, 0.0, 0.0]
    assert mixer.gyro_omega([x * x for x in w_c]) == pytest.approx(10.0)
    # negative squared speeds of the ideal mixer count as stopped rotors
    assert mixer.gyro_omega([-4.0, 9.0, 0.0, 0.0, 0.0, 0.0]) == pytest.approx(3.0)


def test_plants_use_the_same_omega():
    v = load_vehicle()
    w = [900.0, 1000.0, 1100.0, 950.0, 1050.0, 1020.0]
    w2 = [x * x for x in w]
    omega = -w[0] + w[1] - w[2] + w[3] - w[4] + w[5]
    u = PaperPlant(v).command(w2)
    assert u[4] == pytest.approx(omega, rel=1e-12)
    np.testing.assert_allclose(u[:4], EXPECTED_M @ np.array(w2), rtol=1e-12, atol=1e-12)
    # rigid body: net rotor angular momentum along z_b is -Jr * omega (docs/paper.md, section 1)
    rb = RigidBodyPlant(v)
    h_z = rb.rotor_wrench(w)[4]
    assert h_z == pytest.approx(-v.rotors.rotor_inertia_kgm2 * omega, rel=1e-12)


_factors = st.lists(st.floats(min_value=0.6, max_value=1.4), min_size=6, max_size=6)


@settings(max_examples=200, deadline=None)
@given(factors=_factors, scale=st.floats(min_value=1e4, max_value=2e6))
def test_feasible_wrench_round_trip(factors, scale):
    """U produced by positive rotor speeds near a common level is reproduced exactly by the clipped mixer.

    w2 = c (1 + delta) with |delta_i| <= 0.4: the minimum-norm solution M+ U is the projection of w2 on the
    row space of M, which contains the constant vector, so it differs from c by at most 0.4 sqrt(6) c < c
    and stays positive: the clipping is inactive and wrench(rotor_speed_sq(U)) must equal U.
    """
    mixer = Mixer(Rotors())
    w2 = [scale * f for f in factors]
    u = mixer.wrench(w2)
    out = mixer.rotor_speed_sq(*u)
    assert all(v >= 0.0 for v in out)
    back = mixer.wrench(out)
    tol = 1e-9 * u[0]
    for a, b_ in zip(back, u):
        assert abs(a - b_) <= tol


@settings(max_examples=200, deadline=None)
@given(u=st.tuples(st.floats(-50, 50), st.floats(-20, 20), st.floats(-20, 20), st.floats(-5, 5)))
def test_clipped_mixer_never_negative_and_ideal_is_exact(u):
    clipped = Mixer(Rotors()).rotor_speed_sq(*u)
    assert all(v >= 0.0 for v in clipped)
    ideal = Mixer(Rotors(), clip_low=False)
    back = ideal.wrench(ideal.rotor_speed_sq(*u))
    np.testing.assert_allclose(back, u, rtol=1e-9, atol=1e-9)
