"""The airframe description both sides read: the body, the rotor table, the ESC curve, home.

The simulator builds its physics on one (``sim.params.VehicleParams`` is an airframe plus drag and ground);
the flight controller keeps its own copy as its configuration (``firmware_model/data/airframe.toml``), as
ArduCopter keeps FRAME_CLASS and its MOT_* parameters. A model error is a difference between the two.

Geometry -> the allocation matrix M of the paper (docs/paper.md): row 1 total thrust U1 [N], rows 2-3 the
roll and pitch differential thrusts U2, U3 [N] (torques l U2, l U3), row 4 the yaw torque U4 [N m]. For
rotor i at azimuth a_i (from +x_b towards +y_b) spinning s_i (+1 counter-clockwise seen from above):
    U1 += b w_i^2,  U2 += b sin(a_i) w_i^2,  U3 += -b cos(a_i) w_i^2,  U4 += -s_i d w_i^2
With the default geometry this is exactly the paper's M (with d in the yaw row).

The ESC curve, PWM pulse width <-> rotor speed:
    throttle x = (pwm - pwm_min) / (pwm_max - pwm_min), clipped to [0, 1]
    normalised thrust t = (1 - e) x + e x^2          (ArduPilot's MOT_THST_EXPO curve, e = thrust_expo)
    rotor speed omega = omega_max * sqrt(t)          (thrust = b omega^2, so thrust = t * b omega_max^2)
The simulator applies it to the PWM it receives; the flight controller inverts it with its own airframe.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

from hexlink.link.config import ConfigError, from_dict, load_toml

Matrix = tuple[tuple[float, ...], ...]
A = TypeVar("A", bound="Airframe")


@dataclass(frozen=True)
class Body:
    mass_kg: float = 1.83
    ixx_kgm2: float = 0.0216
    iyy_kgm2: float = 0.0216
    izz_kgm2: float = 0.0432
    gravity_mps2: float = 9.8

    def __post_init__(self) -> None:
        for name in ("mass_kg", "ixx_kgm2", "iyy_kgm2", "izz_kgm2", "gravity_mps2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"body.{name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class Rotors:
    arm_length_m: float = 0.30
    thrust_coeff: float = 2.98e-6
    yaw_drag_coeff: float = 2.98e-6
    rotor_inertia_kgm2: float = 3.357e-5
    azimuth_deg: tuple[float, ...] = (180.0, 120.0, 60.0, 0.0, -60.0, -120.0)
    spin: tuple[int, ...] = (1, -1, 1, -1, 1, -1)
    omega_max_radps: float = 1500.0
    omega_min_radps: float = 0.0
    motor_time_constant_s: float = 0.02
    limit_rotor_speed: bool = False

    def __post_init__(self) -> None:
        if len(self.azimuth_deg) != 6 or len(self.spin) != 6:
            raise ConfigError("rotors: a hexacopter needs 6 azimuths and 6 spin directions")
        if any(s not in (-1, 1) for s in self.spin):
            raise ConfigError(f"rotors.spin entries must be +1 or -1, got {self.spin}")
        for name in ("arm_length_m", "thrust_coeff", "yaw_drag_coeff", "omega_max_radps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"rotors.{name} must be positive, got {value!r}")
        if not 0 <= self.omega_min_radps < self.omega_max_radps:
            raise ConfigError("rotors: need 0 <= omega_min_radps < omega_max_radps")
        if not (self.motor_time_constant_s >= 0 and self.rotor_inertia_kgm2 >= 0):
            raise ConfigError("rotors: motor_time_constant_s and rotor_inertia_kgm2 must be >= 0")


@dataclass(frozen=True)
class Esc:
    pwm_min_us: int = 1000
    pwm_max_us: int = 2000
    thrust_expo: float = 0.65

    def __post_init__(self) -> None:
        if not self.pwm_min_us < self.pwm_max_us:
            raise ConfigError("esc: pwm_min_us must be below pwm_max_us")
        if not 0.0 <= self.thrust_expo <= 1.0:
            raise ConfigError(f"esc.thrust_expo must be in [0, 1], got {self.thrust_expo}")


@dataclass(frozen=True)
class Home:
    """Where the local frame's origin is on the earth (what ground stations show on the map)."""

    latitude_deg: float = -35.363261
    longitude_deg: float = 149.165230
    altitude_amsl_m: float = 584.0


@dataclass(frozen=True)
class Airframe:
    body: Body = field(default_factory=Body)
    rotors: Rotors = field(default_factory=Rotors)
    esc: Esc = field(default_factory=Esc)
    home: Home = field(default_factory=Home)

    def with_body(self: A, **changes: float) -> A:
        """A copy with body fields changed (mass and inertia errors of the robustness tests)."""
        return dataclasses.replace(self, body=dataclasses.replace(self.body, **changes))

    def with_inertia_scale(self: A, scale: float) -> A:
        b = self.body
        return self.with_body(ixx_kgm2=b.ixx_kgm2 * scale, iyy_kgm2=b.iyy_kgm2 * scale,
                              izz_kgm2=b.izz_kgm2 * scale)

    def airframe(self) -> Airframe:
        """Just the airframe sections (a vehicle description with its physics left out)."""
        return Airframe(self.body, self.rotors, self.esc, self.home)

    @property
    def hover_omega_radps(self) -> float:
        """Rotor speed at which six rotors hold the weight: sqrt(m g / 6 b)."""
        return math.sqrt(self.body.mass_kg * self.body.gravity_mps2 / (6.0 * self.rotors.thrust_coeff))


AIRFRAME_SECTIONS = tuple(f.name for f in dataclasses.fields(Airframe))


def load_airframe(path: str | Path, skip_sections: tuple[str, ...] = ()) -> Airframe:
    """An airframe from TOML. ``skip_sections`` names tables the reader knows it does not model (a flight
    controller reading a simulator's vehicle file skips its physics); any other unknown table is an error."""
    data = load_toml(path)
    return from_dict(Airframe, {k: v for k, v in data.items() if k not in skip_sections}, where=str(path))


# --- geometry ----------------------------------------------------------------------------------------------

def _clean(v: float) -> float:
    return 0.0 if abs(v) < 1e-15 else v


@functools.lru_cache(maxsize=64)
def allocation_matrix(rotors: Rotors) -> Matrix:
    """The 4 x 6 matrix M with U = M (w_1^2 ... w_6^2) (one per rotor table: a batch of vehicles shares it)."""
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

    The net rotor angular momentum along z_b is -Jr * omega (docs/paper.md, conventions).
    """
    return -sum(s * w for s, w in zip(rotors.spin, omegas, strict=True))


# --- the ESC curve -----------------------------------------------------------------------------------------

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
        if not t > 0.0:                     # NaN too: a command that is not a number stops the motor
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
