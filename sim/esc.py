"""The ESC and motor curve: PWM pulse width <-> rotor speed.

throttle x = (pwm - pwm_min) / (pwm_max - pwm_min), clipped to [0, 1]
normalised thrust t = (1 - e) x + e x^2          (ArduPilot's MOT_THST_EXPO curve, e = thrust_expo)
rotor speed omega = omega_max * sqrt(t)          (thrust = b omega^2, so thrust = t * b omega_max^2)

The simulator applies it to the PWM it receives; the flight controller inverts it with its own copy of
the parameters to turn commanded rotor speeds into PWM.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.params import Esc, Rotors


@dataclass(frozen=True)
class EscCurve:
    pwm_min_us: float
    pwm_max_us: float
    thrust_expo: float
    omega_max_radps: float

    @classmethod
    def from_params(cls, esc: Esc, rotors: Rotors) -> EscCurve:
        return cls(float(esc.pwm_min_us), float(esc.pwm_max_us), esc.thrust_expo, rotors.omega_max_radps)

    def omega_from_pwm(self, pwm_us: float) -> float:
        x = (pwm_us - self.pwm_min_us) / (self.pwm_max_us - self.pwm_min_us)
        if x <= 0.0 or x != x:  # NaN counts as stopped
            return 0.0
        if x > 1.0:
            x = 1.0
        e = self.thrust_expo
        return self.omega_max_radps * math.sqrt((1.0 - e) * x + e * x * x)

    def pwm_from_omega_sq(self, omega_sq: float) -> float:
        """Exact inverse of ``omega_from_pwm`` (before rounding to whole microseconds)."""
        t = omega_sq / (self.omega_max_radps * self.omega_max_radps)
        if t <= 0.0:
            return self.pwm_min_us
        if t >= 1.0:
            return self.pwm_max_us
        e = self.thrust_expo
        if e < 1e-9:
            x = t
        else:
            a = 1.0 - e
            x = (-a + math.sqrt(a * a + 4.0 * e * t)) / (2.0 * e)
        return self.pwm_min_us + x * (self.pwm_max_us - self.pwm_min_us)
