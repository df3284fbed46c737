"""What the built-in laws share: the controller's model of the vehicle (``ModelConstants``), the measurement they
read (the paper's state s, Euler-angle rates from the frame's body rates: ``euler_measurement``) and the tilt of
the thrust axis (``tilt_cosine``). Plain floats: the batch kernel compiles these functions too."""

from __future__ import annotations

import math
from typing import NamedTuple

from hexlink.link.airframe import Airframe
from hexlink.link.kinematics import body_rates_to_euler_rates

MIN_TILT_COSINE = 0.2  # cos(phi) cos(theta) floor in the thrust compensation (78 deg of tilt)


class ModelConstants(NamedTuple):
    """The controller's *model* of the vehicle (nominal, or the true mass in "SMC model m")."""

    m: float
    g: float
    ix: float
    iy: float
    iz: float
    l: float
    jr: float

    @classmethod
    def from_airframe(cls, v: Airframe) -> ModelConstants:
        return cls(v.body.mass_kg, v.body.gravity_mps2, v.body.ixx_kgm2, v.body.iyy_kgm2, v.body.izz_kgm2,
                   v.rotors.arm_length_m, v.rotors.rotor_inertia_kgm2)


def euler_measurement(frame) -> tuple[float, ...]:
    """The paper's controller state s from a sensor frame (x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r): the body
    rates become Euler-angle rates."""
    droll, dpitch, dyaw = body_rates_to_euler_rates(frame[6], frame[7], frame[9], frame[10], frame[11])
    return (frame[0], frame[1], frame[2], frame[3], frame[4], frame[5], frame[6], frame[7], frame[8],
            droll, dpitch, dyaw)


def tilt_cosine(phi: float, theta: float) -> float:
    c = math.cos(phi) * math.cos(theta)
    return c if c > MIN_TILT_COSINE else MIN_TILT_COSINE
