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


def _clipped(w2: float, clip: bool, hi: float) -> float:
    if clip:
        if w2 < 0.0:
            return 0.0
        if w2 > hi:
            return hi
    return w2


def _row(r, u1: float, u2: float, u3: float, u4: float) -> float:
    return r[0] * u1 + r[1] * u2 + r[2] * u3 + r[3] * u4


def mix(T: MixerTable, u1: float, u2: float, u3: float, u4: float) -> tuple[float, ...]:
    """Squared rotor speeds for a wrench command; clipped unless the mixer is the ideal one."""
    p, clip, hi = T.pinv, T.clip, T.omega_sq_max
    return (_clipped(_row(p[0], u1, u2, u3, u4), clip, hi), _clipped(_row(p[1], u1, u2, u3, u4), clip, hi),
            _clipped(_row(p[2], u1, u2, u3, u4), clip, hi), _clipped(_row(p[3], u1, u2, u3, u4), clip, hi),
            _clipped(_row(p[4], u1, u2, u3, u4), clip, hi), _clipped(_row(p[5], u1, u2, u3, u4), clip, hi))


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
