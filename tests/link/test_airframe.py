"""The airframe both sides read (hexlink.link.airframe): the ESC curve."""

from __future__ import annotations

import math

import pytest

from hexlink.link.airframe import Esc, EscCurve, Rotors


@pytest.fixture(params=[0.0, 0.65, 1.0], ids=["expo0", "expo065", "expo1"])
def curve(request) -> EscCurve:
    return EscCurve.from_params(Esc(thrust_expo=request.param), Rotors())


def test_esc_round_trip_all_pwm(curve):
    for p in range(1000, 2001):
        w = curve.omega_from_pwm(float(p))
        assert abs(curve.pwm_from_omega_sq(w * w) - p) < 1e-6, p


def test_esc_end_points(curve):
    assert curve.omega_from_pwm(1000.0) == 0.0
    assert curve.omega_from_pwm(2000.0) == pytest.approx(1500.0, rel=1e-12)
    assert curve.omega_from_pwm(900.0) == 0.0
    assert curve.omega_from_pwm(2500.0) == pytest.approx(1500.0, rel=1e-12)
    assert curve.omega_from_pwm(float("nan")) == 0.0
    assert curve.pwm_from_omega_sq(0.0) == 1000.0
    assert curve.pwm_from_omega_sq(-5.0) == 1000.0
    assert curve.pwm_from_omega_sq(1500.0**2) == 2000.0
    assert curve.pwm_from_omega_sq(4000.0**2) == 2000.0


def test_esc_monotonic(curve):
    w = [curve.omega_from_pwm(float(p)) for p in range(1000, 2001)]
    assert all(b > a for a, b in zip(w, w[1:]))


def test_esc_thrust_expo_curve_shape():
    """t = (1 - e) x + e x^2 and omega = omega_max sqrt(t): check at half throttle."""
    c = EscCurve.from_params(Esc(thrust_expo=0.65), Rotors())
    t = 0.35 * 0.5 + 0.65 * 0.25
    assert c.omega_from_pwm(1500.0) == pytest.approx(1500.0 * math.sqrt(t), rel=1e-12)
    lin = EscCurve.from_params(Esc(thrust_expo=1.0), Rotors())
    assert lin.omega_from_pwm(1500.0) == pytest.approx(750.0, rel=1e-12)
