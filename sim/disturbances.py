"""Disturbances as data: force/torque steps and impulses, thrust loss, state jumps, wind, motor failures.

A schedule is evaluated at any time t (inside every RK4 stage) and returns one flat tuple
    (Fx, Fy, Fz, tau_x, tau_y, tau_z, thrust_scale, wind_x, wind_y, wind_z)
with forces in the world frame [N], torques about the body axes [N m] (the paper adds them to the
Euler-angle accelerations), the factor on total thrust U1 and the wind velocity [m/s], all NWU / FLU.
State jumps are discrete events applied between integration steps; so are motor failures, which change what each
motor makes of its command (``motor_health``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hexlink.link.config import ConfigError, from_dict, load_toml

INF = math.inf
NO_DISTURBANCE = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ForceTorque:
    """External force (world) and torque (body) applied for t_start <= t < t_end (an impulse if short)."""

    t_start_s: float
    t_end_s: float = INF
    force_N: tuple[float, float, float] = (0.0, 0.0, 0.0)
    torque_Nm: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ThrustScale:
    """Total thrust multiplied by ``factor`` for t_start <= t < t_end (the paper's loss of lift)."""

    t_start_s: float
    factor: float
    t_end_s: float = INF


@dataclass(frozen=True)
class StateJump:
    """At t, the position and the Euler angles jump by the given amounts; velocities are unchanged."""

    t_s: float
    position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    euler_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Wind:
    """Steady wind plus sinusoidal gusts with seeded random phases (acts through the drag model)."""

    steady_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_amplitude_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_period_s: float = 4.0
    seed: int = 0


@dataclass(frozen=True)
class MotorFailure:
    """From t_start_s, motor ``motor`` (1..6, the order of the rotor table) makes ``factor`` of the thrust it is
    commanded: 0 is a dead motor or ESC (its speed target drops to zero and the rotor spins down with the motor lag),
    0.5 a damaged propeller."""

    t_start_s: float
    motor: int
    factor: float = 0.0

    def __post_init__(self) -> None:
        if not (isinstance(self.motor, int) and 1 <= self.motor <= 6):
            raise ConfigError(f"motors: motor must be 1..6, got {self.motor!r}")
        if not 0.0 <= self.factor <= 1.0:
            raise ConfigError(f"motors: factor must be in [0, 1], got {self.factor!r}")
        if not (math.isfinite(self.t_start_s) and self.t_start_s >= 0):
            raise ConfigError(f"motors: t_start_s must be >= 0, got {self.t_start_s!r}")


@dataclass(frozen=True)
class DisturbanceSpec:
    forces: tuple[ForceTorque, ...] = ()
    thrust: tuple[ThrustScale, ...] = ()
    jumps: tuple[StateJump, ...] = ()
    wind: Wind | None = None
    motors: tuple[MotorFailure, ...] = ()

    @classmethod
    def from_dict(cls, data: dict) -> DisturbanceSpec:
        return from_dict(cls, data, "disturbances")


@dataclass
class DisturbanceSchedule:
    spec: DisturbanceSpec = field(default_factory=DisturbanceSpec)

    def __post_init__(self) -> None:
        w = self.spec.wind
        self._wind_steady = w.steady_mps if w else (0.0, 0.0, 0.0)
        self._gust = None
        if w and any(a != 0.0 for a in w.gust_amplitude_mps):
            if w.gust_period_s <= 0:
                raise ConfigError("wind.gust_period_s must be positive")
            phases = np.random.default_rng(w.seed).uniform(0.0, 2.0 * math.pi, size=(3, 2))
            self._gust = (w.gust_amplitude_mps, 2.0 * math.pi / w.gust_period_s,
                          [tuple(float(v) for v in row) for row in phases])
        self._constant = not (self.spec.forces or self.spec.thrust or self._gust)
        self._pending_jumps = sorted(self.spec.jumps, key=lambda j: j.t_s)
        ws = self._wind_steady
        self._base = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, ws[0], ws[1], ws[2])
        self.motor_events = tuple(sorted({m.t_start_s for m in self.spec.motors}))

    def motor_health(self, t: float) -> tuple[float, ...] | None:
        """What each motor makes of its thrust command at t (None while every motor is whole)."""
        health = [1.0] * 6
        for m in self.spec.motors:
            if m.t_start_s <= t + 1e-12:
                health[m.motor - 1] *= m.factor
        return None if all(h == 1.0 for h in health) else tuple(health)

    @property
    def constant(self) -> bool:
        return self._constant

    @property
    def wind_steady(self) -> tuple[float, float, float]:
        return self._wind_steady

    @property
    def gust(self) -> tuple[tuple[float, float, float], float, list[tuple[float, float]]] | None:
        """(amplitudes, angular frequency, phases per axis) of the gusts, None without gusts."""
        return self._gust

    def at(self, t: float) -> tuple[float, ...]:
        if self._constant:
            return self._base
        fx = fy = fz = tx = ty = tz = 0.0
        for ev in self.spec.forces:
            if ev.t_start_s <= t < ev.t_end_s:
                fx += ev.force_N[0]
                fy += ev.force_N[1]
                fz += ev.force_N[2]
                tx += ev.torque_Nm[0]
                ty += ev.torque_Nm[1]
                tz += ev.torque_Nm[2]
        scale = 1.0
        for ev in self.spec.thrust:
            if ev.t_start_s <= t < ev.t_end_s:
                scale *= ev.factor
        wx, wy, wz = self._wind_steady
        if self._gust is not None:
            amp, omega, phases = self._gust
            wx += amp[0] * (0.6 * math.sin(omega * t + phases[0][0]) + 0.4 * math.sin(2.7 * omega * t + phases[0][1]))
            wy += amp[1] * (0.6 * math.sin(omega * t + phases[1][0]) + 0.4 * math.sin(2.7 * omega * t + phases[1][1]))
            wz += amp[2] * (0.6 * math.sin(omega * t + phases[2][0]) + 0.4 * math.sin(2.7 * omega * t + phases[2][1]))
        return (fx, fy, fz, tx, ty, tz, scale, wx, wy, wz)

    def jumps_due(self, t: float) -> list[StateJump]:
        """Jumps with time <= t that have not been applied yet (each is returned once)."""
        due = []
        while self._pending_jumps and self._pending_jumps[0].t_s <= t + 1e-12:
            due.append(self._pending_jumps.pop(0))
        return due


def paper_disturbance(kind: str, mass_kg: float, gravity_mps2: float, t_d: float = 10.0,
                      z_ref_m: float = 5.0) -> DisturbanceSpec:
    """The three readings of the paper's "30 % for altitude and pi/180 for each angle" (docs/paper.md, section 4)."""
    deg = math.pi / 180.0
    if kind == "none" or kind == "noise":
        return DisturbanceSpec()
    if kind == "jump":
        return DisturbanceSpec(jumps=(StateJump(t_d, position_m=(0.0, 0.0, -0.3 * z_ref_m),
                                                euler_rad=(deg, deg, deg)),))
    if kind == "load":
        return DisturbanceSpec(forces=(ForceTorque(t_d, force_N=(0.0, 0.0, -0.3 * mass_kg * gravity_mps2),
                                                   torque_Nm=(deg, deg, deg)),))
    if kind == "loss":
        return DisturbanceSpec(forces=(ForceTorque(t_d, torque_Nm=(deg, deg, deg)),),
                               thrust=(ThrustScale(t_d, 0.7),))
    raise ConfigError(f"unknown paper disturbance {kind!r}; expected none, jump, load, loss or noise")


def from_options(opts, mass_kg: float, gravity_mps2: float) -> DisturbanceSpec:
    """The schedule the simulator's options (``sim.options.SimOptions``) ask for: ``--disturbances FILE``, else
    ``--paper-disturbance`` at ``--disturbance-time`` for this vehicle, else none."""
    if opts.disturbances:
        return from_dict(DisturbanceSpec, load_toml(opts.disturbances), opts.disturbances)
    if opts.paper_disturbance:
        return paper_disturbance(opts.paper_disturbance, mass_kg, gravity_mps2, opts.disturbance_time)
    return DisturbanceSpec()
