"""Vehicle parameters as data: the paper's Table 1 plus what a SITL needs (loaded from TOML)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from hexlink.config import ConfigError, from_dict, load_toml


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
class Drag:
    linear_N_per_mps: tuple[float, float, float] = (0.25, 0.25, 0.25)
    angular_Nm_per_radps: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Ground:
    penalty_omega_radps: float = 50.0
    friction_per_s: float = 20.0
    level_stiffness_per_s2: float = 400.0
    level_damping_per_s: float = 40.0


@dataclass(frozen=True)
class Home:
    latitude_deg: float = -35.363261
    longitude_deg: float = 149.165230
    altitude_amsl_m: float = 584.0


@dataclass(frozen=True)
class VehicleParams:
    body: Body = field(default_factory=Body)
    rotors: Rotors = field(default_factory=Rotors)
    esc: Esc = field(default_factory=Esc)
    drag: Drag = field(default_factory=Drag)
    ground: Ground = field(default_factory=Ground)
    home: Home = field(default_factory=Home)

    def with_body(self, **changes: float) -> VehicleParams:
        """A copy with body fields changed (mass and inertia errors of the robustness tests)."""
        return dataclasses.replace(self, body=dataclasses.replace(self.body, **changes))

    def with_inertia_scale(self, scale: float) -> VehicleParams:
        b = self.body
        return self.with_body(ixx_kgm2=b.ixx_kgm2 * scale, iyy_kgm2=b.iyy_kgm2 * scale,
                              izz_kgm2=b.izz_kgm2 * scale)

    @property
    def hover_omega_radps(self) -> float:
        """Rotor speed at which six rotors hold the weight: sqrt(m g / 6 b)."""
        return math.sqrt(self.body.mass_kg * self.body.gravity_mps2 / (6.0 * self.rotors.thrust_coeff))


DEFAULT_VEHICLE_FILE = "hexacopter.toml"


def default_vehicle_path() -> Path:
    return Path(__file__).resolve().parent / "data" / DEFAULT_VEHICLE_FILE


def load_vehicle(path: str | Path | None = None) -> VehicleParams:
    """Load vehicle parameters; ``None`` loads the shipped ``hexacopter.toml`` (Table 1 defaults)."""
    source = default_vehicle_path() if path is None else Path(path)
    return from_dict(VehicleParams, load_toml(source), where=str(source))
