"""Rotor geometry -> the allocation matrix M of the paper (CORRECTIONS.md section 2).

Row 1 total thrust U1 [N], rows 2-3 the roll and pitch differential thrusts U2, U3 [N] (torques l U2,
l U3), row 4 the yaw torque U4 [N m]. For rotor i at azimuth a_i (from +x_b towards +y_b) spinning
s_i (+1 counter-clockwise seen from above):
    U1 += b w_i^2,  U2 += b sin(a_i) w_i^2,  U3 += -b cos(a_i) w_i^2,  U4 += -s_i d w_i^2
With the default geometry this is exactly the paper's M (with d in the yaw row).
"""

from __future__ import annotations

import math

from sim.params import Rotors

Matrix = tuple[tuple[float, ...], ...]


def _clean(v: float) -> float:
    return 0.0 if abs(v) < 1e-15 else v


def allocation_matrix(rotors: Rotors) -> Matrix:
    """The 4 x 6 matrix M with U = M (w_1^2 ... w_6^2)."""
    b, d = rotors.thrust_coeff, rotors.yaw_drag_coeff
    az = [math.radians(a) for a in rotors.azimuth_deg]
    return (
        tuple(b for _ in az),
        tuple(_clean(b * math.sin(a)) for a in az),
        tuple(_clean(-b * math.cos(a)) for a in az),
        tuple(float(-s * d) for s in rotors.spin),
    )


def gyro_omega(rotors: Rotors, omegas: tuple[float, ...] | list[float]) -> float:
    """The paper's omega of eq (12): -w1 + w2 - w3 + w4 - w5 + w6, i.e. -sum(s_i w_i).

    The net rotor angular momentum along z_b is -Jr * omega (CORRECTIONS.md section 1).
    """
    return -sum(s * w for s, w in zip(rotors.spin, omegas, strict=True))
