"""Disturbances as data: force/torque steps and impulses, thrust loss, state jumps, wind, motor failures.

A schedule is evaluated at any time t (inside every RK4 stage) and returns one flat tuple
    (Fx, Fy, Fz, tau_x, tau_y, tau_z, thrust_scale, wind_x, wind_y, wind_z)
with forces in the world frame [N], torques about the body axes [N m] (the paper adds them to the
Euler-angle accelerations), the factor on total thrust U1 and the wind velocity [m/s], all NWU / FLU.
State jumps are discrete events applied between integration steps; so are motor failures, which change what each
motor makes of its command (``motor_health``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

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


class DisturbanceTable(NamedTuple):
    """A schedule's forces, thrust factors and wind as a typed record of numbers: what ``disturbance_at`` reads (the
    batch kernel pads the event tables of many vehicles to one length; ``n_forces`` and ``n_thrust`` say how many
    rows count)."""

    constant: bool                                   # no force, thrust or gust event: the same tuple at any t
    forces: tuple[tuple[float, ...], ...]            # rows t_start, t_end, force (3), torque (3)
    n_forces: int
    thrust: tuple[tuple[float, ...], ...]            # rows t_start, t_end, factor
    n_thrust: int
    wind: tuple[float, float, float]                 # steady wind [m/s]
    gust: bool
    gust_amplitude: tuple[float, float, float]       # [m/s]
    gust_omega: float                                # [rad/s]
    gust_phases: tuple[tuple[float, float], ...]     # per axis, the phases of its two sines [rad]

    @classmethod
    @functools.lru_cache(maxsize=256)
    def of(cls, spec: DisturbanceSpec) -> DisturbanceTable:
        w = spec.wind
        steady = tuple(float(v) for v in w.steady_mps) if w else (0.0, 0.0, 0.0)
        gust = bool(w and any(a != 0.0 for a in w.gust_amplitude_mps))
        amplitude, omega, phases = (0.0, 0.0, 0.0), 0.0, ((0.0, 0.0),) * 3
        if gust:
            if w.gust_period_s <= 0:
                raise ConfigError("wind.gust_period_s must be positive")
            rows = np.random.default_rng(w.seed).uniform(0.0, 2.0 * math.pi, size=(3, 2))
            amplitude, omega = tuple(float(v) for v in w.gust_amplitude_mps), 2.0 * math.pi / w.gust_period_s
            phases = tuple((float(a), float(b)) for a, b in rows)
        forces = tuple((ev.t_start_s, ev.t_end_s, *ev.force_N, *ev.torque_Nm) for ev in spec.forces)
        thrust = tuple((ev.t_start_s, ev.t_end_s, ev.factor) for ev in spec.thrust)
        return cls(not (forces or thrust or gust), forces, len(forces), thrust, len(thrust), steady, gust, amplitude,
                   omega, phases)


def disturbance_at(D: DisturbanceTable, t: float) -> tuple[float, ...]:
    """(Fx, Fy, Fz, tau_x, tau_y, tau_z, thrust_scale, wind_x, wind_y, wind_z) at time t (module docstring)."""
    wx, wy, wz = D.wind[0], D.wind[1], D.wind[2]
    if D.constant:
        return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, wx, wy, wz)
    fx = fy = fz = tx = ty = tz = 0.0
    for k in range(D.n_forces):
        ev = D.forces[k]
        if ev[0] <= t < ev[1]:
            fx += ev[2]
            fy += ev[3]
            fz += ev[4]
            tx += ev[5]
            ty += ev[6]
            tz += ev[7]
    scale = 1.0
    for k in range(D.n_thrust):
        ev = D.thrust[k]
        if ev[0] <= t < ev[1]:
            scale *= ev[2]
    if D.gust:
        a, omega, ph = D.gust_amplitude, D.gust_omega, D.gust_phases
        wx += a[0] * (0.6 * math.sin(omega * t + ph[0][0]) + 0.4 * math.sin(2.7 * omega * t + ph[0][1]))
        wy += a[1] * (0.6 * math.sin(omega * t + ph[1][0]) + 0.4 * math.sin(2.7 * omega * t + ph[1][1]))
        wz += a[2] * (0.6 * math.sin(omega * t + ph[2][0]) + 0.4 * math.sin(2.7 * omega * t + ph[2][1]))
    return (fx, fy, fz, tx, ty, tz, scale, wx, wy, wz)


@dataclass
class DisturbanceSchedule:
    """A spec in time: ``at(t)`` (``disturbance_at`` on its table), the state jumps each returned once when due, and
    what each motor makes of its command (``motor_health``)."""

    spec: DisturbanceSpec = field(default_factory=DisturbanceSpec)

    def __post_init__(self) -> None:
        self.table = DisturbanceTable.of(self.spec)
        self._pending_jumps = sorted(self.spec.jumps, key=lambda j: j.t_s)
        self.motor_events = tuple(sorted({m.t_start_s for m in self.spec.motors}))
        # a constant schedule is one tuple at any time: made once, for the hot path
        self._base = disturbance_at(self.table, 0.0) if self.table.constant else None

    def at(self, t: float) -> tuple[float, ...]:
        base = self._base
        return base if base is not None else disturbance_at(self.table, t)

    def motor_health(self, t: float) -> tuple[float, ...] | None:
        """What each motor makes of its thrust command at t (None while every motor is whole)."""
        health = [1.0] * 6
        for m in self.spec.motors:
            if m.t_start_s <= t + 1e-12:
                health[m.motor - 1] *= m.factor
        return None if all(h == 1.0 for h in health) else tuple(health)

    @property
    def constant(self) -> bool:
        return self.table.constant

    def next_jump_s(self) -> float:
        """The time of the next state jump not yet applied (infinity when none is left)."""
        return self._pending_jumps[0].t_s if self._pending_jumps else math.inf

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
