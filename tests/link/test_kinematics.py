"""Angles, quaternions and rates (hexlink.link.kinematics)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hexlink.link.kinematics import (
    body_rates_to_euler_rates,
    euler_rates_to_body_rates,
    euler_to_quat,
    quat_to_euler,
    rotation_matrix,
    wrap_pi,
)

roll_s = st.floats(min_value=-1.5, max_value=1.5)


pitch_s = st.floats(min_value=-1.5, max_value=1.5)


yaw_s = st.floats(min_value=-math.pi, max_value=math.pi, exclude_max=True)


rate_s = st.floats(min_value=-20.0, max_value=20.0)


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


@settings(max_examples=300, deadline=None)
@given(roll=roll_s, pitch=pitch_s, yaw=yaw_s)
def test_euler_quat_round_trip(roll, pitch, yaw):
    q = euler_to_quat(roll, pitch, yaw)
    assert math.fsum(c * c for c in q) == pytest.approx(1.0, abs=1e-12)
    r, p, y = quat_to_euler(*q)
    assert r == pytest.approx(roll, abs=1e-9)
    assert p == pytest.approx(pitch, abs=1e-9)
    assert abs(wrap_pi(y - yaw)) < 1e-9


@settings(max_examples=200, deadline=None)
@given(roll=roll_s, pitch=pitch_s, yaw=yaw_s)
def test_quat_euler_quat_round_trip_up_to_sign(roll, pitch, yaw):
    q = np.array(euler_to_quat(roll, pitch, yaw))
    q2 = np.array(euler_to_quat(*quat_to_euler(*q)))
    assert min(np.abs(q - q2).max(), np.abs(q + q2).max()) < 1e-9


@settings(max_examples=300, deadline=None)
@given(roll=roll_s, pitch=pitch_s, yaw=yaw_s)
def test_rotation_matrix_is_rz_ry_rx(roll, pitch, yaw):
    r = np.array(rotation_matrix(*euler_to_quat(roll, pitch, yaw))).reshape(3, 3)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(r, rz(yaw) @ ry(pitch) @ rx(roll), atol=1e-12)
    # third column = the thrust direction of eqs (2)-(4)
    cph, sph, cth, sth, cps, sps = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                                    math.cos(yaw), math.sin(yaw))
    np.testing.assert_allclose(r[:, 2], [cph * sth * cps + sph * sps, cph * sth * sps - sph * cps, cph * cth],
                               atol=1e-12)


def test_rotation_matrix_known_values():
    # yaw +90 deg: body x (forward) points to world +y
    r = np.array(rotation_matrix(*euler_to_quat(0.0, 0.0, math.pi / 2))).reshape(3, 3)
    np.testing.assert_allclose(r @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    # roll +90 deg: body y (left) points to world +z
    r = np.array(rotation_matrix(*euler_to_quat(math.pi / 2, 0.0, 0.0))).reshape(3, 3)
    np.testing.assert_allclose(r @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    # pitch +90 deg: body x points to world -z (nose down)
    r = np.array(rotation_matrix(*euler_to_quat(0.0, math.pi / 2, 0.0))).reshape(3, 3)
    np.testing.assert_allclose(r @ [1, 0, 0], [0, 0, -1], atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(roll=roll_s, pitch=pitch_s, dr=rate_s, dp=rate_s, dy=rate_s)
def test_euler_rates_body_rates_round_trip(roll, pitch, dr, dp, dy):
    p, q, r = euler_rates_to_body_rates(roll, pitch, dr, dp, dy)
    back = body_rates_to_euler_rates(roll, pitch, p, q, r)
    # conditioning ~ 1 / cos(pitch) <= 1 / cos(1.5) ~ 14
    np.testing.assert_allclose(back, (dr, dp, dy), atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(roll=roll_s, pitch=pitch_s, yaw=yaw_s, dr=rate_s, dp=rate_s, dy=rate_s)
def test_body_rates_match_numerical_derivative_of_r(roll, pitch, yaw, dr, dp, dy):
    """[w]x = R^T dR/dt: the body rates are the ones of the rotating frame, not just an inverse pair."""
    h = 1e-6
    r0 = rz(yaw) @ ry(pitch) @ rx(roll)
    rp = rz(yaw + h * dy) @ ry(pitch + h * dp) @ rx(roll + h * dr)
    rm = rz(yaw - h * dy) @ ry(pitch - h * dp) @ rx(roll - h * dr)
    w = r0.T @ (rp - rm) / (2 * h)
    expected = (w[2, 1], w[0, 2], w[1, 0])
    np.testing.assert_allclose(euler_rates_to_body_rates(roll, pitch, dr, dp, dy), expected, atol=1e-5)


@pytest.mark.parametrize(
    "angle, expected",
    [
        (0.0, 0.0),
        (1.0, 1.0),
        (-1.0, -1.0),
        (math.pi, -math.pi),  # [-pi, pi): +pi maps to -pi
        (-math.pi, -math.pi),
        (3 * math.pi / 2, -math.pi / 2),
        (-3 * math.pi / 2, math.pi / 2),
        (2 * math.pi + 0.25, 0.25),
        (-4 * math.pi - 0.25, -0.25),
        (101 * math.pi + 0.5, -math.pi + 0.5),
    ],
)
def test_wrap_pi_values(angle, expected):
    assert wrap_pi(angle) == pytest.approx(expected, abs=1e-9)


@settings(max_examples=300, deadline=None)
@given(a=st.floats(min_value=-100.0, max_value=100.0))
def test_wrap_pi_is_equivalent_angle(a):
    w = wrap_pi(a)
    assert -math.pi <= w <= math.pi
    k = (a - w) / (2 * math.pi)
    assert k == pytest.approx(round(k), abs=1e-9)


def test_wrap_pi_half_open_at_one_ulp_below_minus_pi():
    a = float(np.nextafter(-math.pi, -10.0))
    assert -math.pi <= wrap_pi(a) < math.pi
