"""The flight pack: open-circuit voltage against the state of charge, internal resistance, capacity, and the
current the rotors draw for their thrust.

Transport-free physics (docs/autopilot.md, "The battery"):

- electrical power: per rotor, momentum theory's ideal induced power T^1.5 / sqrt(2 rho A) with T = b omega^2,
  over the figure of merit and the motor-and-ESC efficiency; plus the avionics' constant draw;
- the pack as an ideal source V_oc(SoC) (cells in series, a piecewise-linear LiPo table per cell) behind its
  internal resistance R. A constant-power load P then draws I = (V_oc - sqrt(V_oc^2 - 4 R P)) / (2 R) at the
  terminal voltage V = V_oc - I R (beyond the pack's largest power, V_oc^2 / 4 R, it is held at I = V_oc / 2 R);
- the charge drawn integrates I over time (``step``: the current at the start of the interval, held over it).

The pack observes the physics and never changes it: the motors turn as commanded whatever the voltage (a sagging
pack limits real motors; this one does not, so no trajectory depends on the battery). Below empty the cell
voltage stays at the table's 0 % value.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence

from sim.params import BatteryParams

AS_PER_MAH = 3.6          # ampere-seconds in one mAh


class Pack:
    """The pack's state (charge drawn, energy, the last current and voltage) and its update."""

    __slots__ = ("params", "capacity_as", "_soc", "_ocv", "_k_power", "_avionics_w", "_r", "consumed_as",
                 "energy_j", "current_a", "voltage_v", "power_w")

    def __init__(self, params: BatteryParams, thrust_coeff: float):
        self.params = params
        self.capacity_as = params.capacity_mah * AS_PER_MAH
        self._soc = tuple(params.soc_points)
        self._ocv = tuple(params.cells * v for v in params.cell_ocv_v)
        area = math.pi * (0.5 * params.rotor_diameter_m) ** 2
        # P = T^1.5 / (sqrt(2 rho A) FM eta) with T = b omega^2, so P = k omega^2 sqrt(omega^2)
        self._k_power = thrust_coeff ** 1.5 / (math.sqrt(2.0 * params.air_density_kgpm3 * area)
                                               * params.figure_of_merit * params.motor_esc_efficiency)
        self._avionics_w = params.avionics_w
        self._r = params.internal_resistance_ohm
        self.consumed_as = 0.0
        self.energy_j = 0.0
        self.power_w = params.avionics_w
        self.current_a, self.voltage_v = self.load(self.power_w)

    # --- state ---------------------------------------------------------------------------------------
    @property
    def consumed_mah(self) -> float:
        return self.consumed_as / AS_PER_MAH

    @property
    def state_of_charge(self) -> float:
        """0..1 (0 below empty)."""
        return max(0.0, self.params.initial_charge - self.consumed_as / self.capacity_as)

    def open_circuit_v(self, soc: float | None = None) -> float:
        """The pack's resting voltage at ``soc`` (default: now), interpolated in the cell table."""
        s = self.state_of_charge if soc is None else min(1.0, max(0.0, soc))
        xs, ys = self._soc, self._ocv
        i = min(bisect_right(xs, s), len(xs) - 1)
        x0, x1, y0, y1 = xs[i - 1], xs[i], ys[i - 1], ys[i]
        return y0 + (y1 - y0) * (s - x0) / (x1 - x0)

    # --- load ----------------------------------------------------------------------------------------
    def rotor_power_w(self, omega_sq: Sequence[float]) -> float:
        """Electrical power [W] of the six rotors at squared speeds ``omega_sq`` [rad^2/s^2]."""
        k = self._k_power
        return k * sum(w2 * math.sqrt(w2) for w2 in omega_sq if w2 > 0.0)

    def load(self, power_w: float, v_oc: float | None = None) -> tuple[float, float]:
        """(current [A], terminal voltage [V]) for a constant-power load of ``power_w`` on the pack."""
        v = self.open_circuit_v() if v_oc is None else v_oc
        r = self._r
        if r == 0.0:
            return power_w / v, v
        disc = v * v - 4.0 * r * power_w
        i = (v - math.sqrt(disc)) / (2.0 * r) if disc > 0.0 else v / (2.0 * r)
        return i, v - i * r

    def step(self, omega_sq: Sequence[float], dt: float) -> None:
        """Draw for ``dt`` seconds what the rotors at ``omega_sq`` and the avionics need."""
        p = self.rotor_power_w(omega_sq) + self._avionics_w
        i, v = self.load(p)
        self.power_w, self.current_a, self.voltage_v = p, i, v
        self.consumed_as += i * dt
        self.energy_j += v * i * dt

    def remaining_pct(self) -> int:
        return int(round(100.0 * self.state_of_charge))
