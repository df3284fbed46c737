"""The mixer: U = (U1, U2, U3, U4) -> six squared rotor speeds, through the pseudoinverse of M.

omega_i^2 = max(0, (M+ U)_i), optionally also <= omega_max^2; U_applied = M omega^2 (docs/paper.md).
M comes from the rotor table of the controller's own airframe (``hexlink.link.airframe``). The law is written once,
as plain functions over floats (``mix``, ``gyro_omega``) and a typed record of plain-float rows (``MixerTable``):
it runs every controller tick (and in every RK4 stage when the paper's continuous-time controller is emulated), and
the batch kernel compiles these very functions with numba.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from hexlink.link.airframe import Rotors, allocation_matrix


class MixerTable(NamedTuple):
    pinv: tuple[tuple[float, float, float, float], ...]     # M+ (6 x 4)
    clip: bool                                              # clip omega^2 to [0, omega_sq_max] (not the ideal one)
    omega_sq_max: float
    spin: tuple[float, ...]                                 # +1 counter-clockwise seen from above, -1 clockwise


def mix(T: MixerTable, u1: float, u2: float, u3: float, u4: float) -> tuple[float, ...]:
    """Squared rotor speeds for a wrench command, M+ U; clipped to [0, omega_sq_max] unless the mixer is the ideal
    one. (Written out row by row: it runs every controller tick.)"""
    p0, p1, p2, p3, p4, p5 = T.pinv[0], T.pinv[1], T.pinv[2], T.pinv[3], T.pinv[4], T.pinv[5]
    w1 = p0[0] * u1 + p0[1] * u2 + p0[2] * u3 + p0[3] * u4
    w2 = p1[0] * u1 + p1[1] * u2 + p1[2] * u3 + p1[3] * u4
    w3 = p2[0] * u1 + p2[1] * u2 + p2[2] * u3 + p2[3] * u4
    w4 = p3[0] * u1 + p3[1] * u2 + p3[2] * u3 + p3[3] * u4
    w5 = p4[0] * u1 + p4[1] * u2 + p4[2] * u3 + p4[3] * u4
    w6 = p5[0] * u1 + p5[1] * u2 + p5[2] * u3 + p5[3] * u4
    if T.clip:
        hi = T.omega_sq_max
        w1 = 0.0 if w1 < 0.0 else (hi if w1 > hi else w1)
        w2 = 0.0 if w2 < 0.0 else (hi if w2 > hi else w2)
        w3 = 0.0 if w3 < 0.0 else (hi if w3 > hi else w3)
        w4 = 0.0 if w4 < 0.0 else (hi if w4 > hi else w4)
        w5 = 0.0 if w5 < 0.0 else (hi if w5 > hi else w5)
        w6 = 0.0 if w6 < 0.0 else (hi if w6 > hi else w6)
    return (w1, w2, w3, w4, w5, w6)


def gyro_omega(T: MixerTable, omega_sq) -> float:
    """Eq (12) from squared speeds (negative entries, possible in the ideal mixer, count as 0)."""
    s = T.spin
    omega = 0.0
    for k in range(6):
        if omega_sq[k] > 0.0:
            omega += s[k] * math.sqrt(omega_sq[k])
    return -omega


class Mixer:
    def __init__(self, rotors: Rotors, clip_low: bool = True, omega_max_radps: float | None = None,
                 lost: frozenset[int] = frozenset()):
        """``lost``: motors (1..6) known to have failed; the pseudoinverse allocates the wrench to the others."""
        self.rotors, self.lost = rotors, frozenset(lost)
        self.matrix = allocation_matrix(rotors)
        m = np.array(self.matrix)
        for motor in self.lost:
            m[:, motor - 1] = 0.0
        pinv = np.linalg.pinv(m)
        for motor in self.lost:
            pinv[motor - 1, :] = 0.0           # exactly nothing, not the pseudoinverse's rounding
        self.pinv: tuple[tuple[float, float, float, float], ...] = tuple(
            tuple(float(v) for v in row) for row in pinv)
        self.clip_low = clip_low
        self.omega_sq_max = math.inf if omega_max_radps is None else omega_max_radps * omega_max_radps
        self.spin = rotors.spin
        self._omega_max = omega_max_radps
        self.table = MixerTable(self.pinv, clip_low, self.omega_sq_max, tuple(float(v) for v in rotors.spin))

    def without(self, motor: int) -> Mixer:
        """The same mixer with ``motor`` (1..6) lost as well: its share goes to the others (motor-loss handling)."""
        if not 1 <= motor <= 6:
            raise ValueError(f"motor must be 1..6, got {motor}")
        return Mixer(self.rotors, self.clip_low, self._omega_max, self.lost | {motor})

    def rotor_speed_sq(self, u1: float, u2: float, u3: float, u4: float) -> tuple[float, ...]:
        """Squared rotor speeds for a wrench command (``mix``)."""
        return mix(self.table, u1, u2, u3, u4)

    def wrench(self, omega_sq: list[float] | tuple[float, ...]) -> tuple[float, float, float, float]:
        """U = M omega^2."""
        m1, m2, m3, m4 = self.matrix
        return (
            sum(a * w for a, w in zip(m1, omega_sq)),
            sum(a * w for a, w in zip(m2, omega_sq)),
            sum(a * w for a, w in zip(m3, omega_sq)),
            sum(a * w for a, w in zip(m4, omega_sq)),
        )

    def gyro_omega(self, omega_sq: list[float] | tuple[float, ...]) -> float:
        """Eq (12) from squared speeds (``gyro_omega``)."""
        return gyro_omega(self.table, omega_sq)
