"""The barometer: the pressure of the ISA standard atmosphere at the vehicle's altitude, with white noise and a
drifting offset (both as altitude) and the rotors' ground effect near the ground. Pascal, kelvin.

Troposphere (below 11 km):  T = T0 - L h,  p = p0 (T / T0)^(g0 M / (R L))  with p0 = 101325 Pa, T0 = 288.15 K,
L = 0.0065 K/m, g0 M / (R L) = 5.25588; h is the altitude above mean sea level (home's plus z).
Measured: p(h + drift + noise) + ground effect. The drift is a random walk (drift sqrt(dt) n per sample). Near
the ground the downwash raises the pressure the port sees, so the altitude reads low: by ``ground_effect_pa``
at hover thrust on the ground, in proportion to the thrust, fading linearly to nothing at
``ground_effect_height_m``. The temperature is the atmosphere's at the true altitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.params import BaroParams
from sim.sensors.base import Truth, streams
from sim.sensors.faults import SensorFaultSpec, active

P0_PA = 101325.0
T0_K = 288.15
LAPSE_K_PER_M = 0.0065
EXPONENT = 5.25588              # g0 M / (R L) of the standard atmosphere


def isa_temperature(h_m: float) -> float:
    """The standard atmosphere's temperature [K] at ``h_m`` metres above mean sea level (troposphere)."""
    return T0_K - LAPSE_K_PER_M * h_m


def isa_pressure(h_m: float) -> float:
    """The standard atmosphere's static pressure [Pa] at ``h_m`` metres above mean sea level (troposphere)."""
    return P0_PA * (1.0 - LAPSE_K_PER_M * h_m / T0_K) ** EXPONENT


def pressure_altitude(p_pa: float) -> float:
    """The altitude [m AMSL] the standard atmosphere gives a pressure: the inverse of ``isa_pressure``."""
    return T0_K / LAPSE_K_PER_M * (1.0 - (p_pa / P0_PA) ** (1.0 / EXPONENT))


@dataclass(frozen=True)
class BaroReading:
    t_s: float                # sample time [s]
    pressure_pa: float
    temperature_k: float


class BaroModel:
    def __init__(self, params: BaroParams, home_altitude_m: float, hover_radps: float, seed: int = 0,
                 faults: SensorFaultSpec | None = None):
        self.p = params
        self.faults = faults or SensorFaultSpec()
        self.home = home_altitude_m
        self.hover_sq = hover_radps * hover_radps
        self.noise, _ = streams(seed, "baro", 2)
        self.drift = 0.0
        self._t: float | None = None
        self._last: tuple[float, float] | None = None

    def ground_effect_pa(self, z_m: float, rotors: tuple[float, ...] | None) -> float:
        """The pressure the downwash adds at height ``z_m`` with these rotor speeds (0 if they are not known)."""
        p = self.p
        if rotors is None or not p.ground_effect_pa:
            return 0.0
        fade = 1.0 - max(z_m, 0.0) / p.ground_effect_height_m
        if fade <= 0.0:
            return 0.0
        thrust = sum(w * w for w in rotors) / (len(rotors) * self.hover_sq)
        return p.ground_effect_pa * thrust * fade

    def sample(self, truth: Truth) -> BaroReading:
        p, t = self.p, truth.t_s
        n = self.noise.draw()
        dt = 0.0 if self._t is None else t - self._t
        self._t = t
        self.drift += p.drift_m_rthz * math.sqrt(dt) * n[1]
        if self._last is not None and active(self.faults.baro_frozen, t):
            return BaroReading(t, *self._last)
        z = truth.position_m[2]
        h = self.home + z
        pressure = isa_pressure(h + self.drift + p.noise_m * n[0]) + self.ground_effect_pa(z, truth.rotor_radps)
        self._last = (pressure, isa_temperature(h))
        return BaroReading(t, *self._last)
