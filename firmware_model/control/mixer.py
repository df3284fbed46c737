"""The mixer: U = (U1, U2, U3, U4) -> six squared rotor speeds, through the pseudoinverse of M.

omega_i^2 = max(0, (M+ U)_i), optionally also <= omega_max^2; U_applied = M omega^2 (docs/paper.md).
M comes from the rotor table of the controller's own airframe (``hexlink.link.airframe``). Precomputed as
plain-float rows: this runs every controller tick (and in every RK4 stage when the paper's continuous-time
controller is emulated).
"""

from __future__ import annotations

import math

import numpy as np

from hexlink.link.airframe import Rotors, allocation_matrix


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

    def without(self, motor: int) -> Mixer:
        """The same mixer with ``motor`` (1..6) lost as well: its share goes to the others (motor-loss handling)."""
        if not 1 <= motor <= 6:
            raise ValueError(f"motor must be 1..6, got {motor}")
        return Mixer(self.rotors, self.clip_low, self._omega_max, self.lost | {motor})

    def rotor_speed_sq(self, u1: float, u2: float, u3: float, u4: float) -> list[float]:
        """Squared rotor speeds for a wrench command; clipped unless the mixer is the ideal one."""
        out = [r0 * u1 + r1 * u2 + r2 * u3 + r3 * u4 for r0, r1, r2, r3 in self.pinv]
        if self.clip_low:
            hi = self.omega_sq_max
            for i, w2 in enumerate(out):
                if w2 < 0.0:
                    out[i] = 0.0
                elif w2 > hi:
                    out[i] = hi
        return out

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
        """Eq (12) from squared speeds (negative entries, possible in the ideal mixer, count as 0)."""
        return -sum(s * math.sqrt(w2) for s, w2 in zip(self.spin, omega_sq) if w2 > 0.0)
