"""The simulated vehicle as data: its airframe (the paper's Table 1: body, rotors, ESC curve, home) plus the
physics only the simulator models (drag, ground contact, the battery, the raw sensors), loaded from TOML
(``sim/data/hexacopter.toml``)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from hexlink.link.airframe import Airframe
from hexlink.link.config import from_dict, load_toml

PHYSICS_SECTIONS = ("drag", "ground", "battery", "sensors")      # what a vehicle file holds beyond its airframe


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
class BatteryParams:
    """The flight pack and what draws on it (``sim.battery``; docs/autopilot.md says where the numbers come from)."""

    cells: int = 4                                   # in series
    capacity_mah: float = 5000.0
    internal_resistance_ohm: float = 0.025           # the whole pack, leads included
    initial_charge: float = 1.0                      # state of charge at the start, 0..1
    # Open-circuit (resting) voltage of one cell against the state of charge: a piecewise-linear table.
    soc_points: tuple[float, ...] = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65,
                                     0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0)
    cell_ocv_v: tuple[float, ...] = (3.27, 3.61, 3.69, 3.71, 3.73, 3.75, 3.77, 3.79, 3.80, 3.82, 3.84, 3.85, 3.87,
                                     3.91, 3.95, 3.98, 4.02, 4.08, 4.11, 4.15, 4.20)
    # The electrical power the rotors draw, from momentum theory: T^1.5 / sqrt(2 rho A) per rotor, over the
    # rotor's figure of merit and the motor-and-ESC efficiency; plus the avionics.
    rotor_diameter_m: float = 0.254                  # 10-inch propellers
    air_density_kgpm3: float = 1.225
    figure_of_merit: float = 0.6
    motor_esc_efficiency: float = 0.7
    avionics_w: float = 5.0

    def __post_init__(self) -> None:
        if self.cells < 1:
            raise ValueError(f"battery.cells must be >= 1, got {self.cells}")
        for name in ("capacity_mah", "rotor_diameter_m", "air_density_kgpm3"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"battery.{name} must be a positive number, got {getattr(self, name)!r}")
        for name in ("internal_resistance_ohm", "avionics_w"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"battery.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("initial_charge", "figure_of_merit", "motor_esc_efficiency"):
            v = getattr(self, name)
            if not (0 < v <= 1 or (name == "initial_charge" and v == 0)):
                raise ValueError(f"battery.{name} must be in (0, 1], got {v!r}")
        soc, ocv = self.soc_points, self.cell_ocv_v
        if len(soc) < 2 or len(soc) != len(ocv):
            raise ValueError("battery.soc_points and battery.cell_ocv_v must be lists of the same length (>= 2)")
        if soc[0] != 0.0 or soc[-1] != 1.0 or any(b <= a for a, b in zip(soc, soc[1:])):
            raise ValueError("battery.soc_points must rise strictly from 0 to 1")
        if any(not (math.isfinite(v) and v > 0) for v in ocv) or any(b < a for a, b in zip(ocv, ocv[1:])):
            raise ValueError("battery.cell_ocv_v must be positive and never fall as the charge rises")


def _check_sensor(where: str, **values: float) -> None:
    """Each value a finite number >= 0 (a name ending in ``_hz`` or ``range``: > 0)."""
    for name, v in values.items():
        positive = name.endswith("_hz") or "range" in name
        if not (math.isfinite(v) and (v > 0 if positive else v >= 0)):
            raise ValueError(f"sensors.{where}.{name} must be a finite number {'> 0' if positive else '>= 0'}, "
                             f"got {v!r}")


@dataclass(frozen=True)
class ImuParams:
    """An MPU-6000-class accelerometer and gyroscope (``sim.sensors.imu``; docs/sensors.md has the reasoning)."""

    rate_hz: float = 400.0
    latency_s: float = 0.0
    accel_noise_density_mps2_rthz: float = 3.9e-3      # 400 ug/sqrt(Hz)
    gyro_noise_density_radps_rthz: float = 8.7e-5      # 0.005 deg/s/sqrt(Hz)
    accel_bias_sigma_mps2: float = 0.05                # turn-on bias left after calibration, per axis
    gyro_bias_sigma_radps: float = 0.005
    accel_bias_walk_mps3_rthz: float = 1.0e-3          # random walk of the bias
    gyro_bias_walk_radps2_rthz: float = 2.0e-5
    accel_scale_sigma: float = 0.002                   # scale-factor error per axis, drawn once
    gyro_scale_sigma: float = 0.002
    accel_range_g: float = 16.0
    gyro_range_radps: float = 34.9                     # 2000 deg/s
    vibration_accel_mps2: float = 0.5                  # per rotor at hover speed, per axis
    vibration_gyro_radps: float = 0.01

    def __post_init__(self) -> None:
        _check_sensor("imu", **{f.name: getattr(self, f.name) for f in dataclasses.fields(self)})


@dataclass(frozen=True)
class MagParams:
    """A magnetometer in the Earth's field at home (``sim.sensors.mag``): WMM2025 at the [home] location, 2026.0."""

    rate_hz: float = 100.0
    latency_s: float = 0.0
    declination_deg: float = 12.67                     # east of true north
    inclination_deg: float = -66.05                    # below the horizontal; negative: the field points up
    intensity_T: float = 5.809e-5
    noise_T: float = 3.0e-7                            # per axis
    hard_iron_T: tuple[float, float, float] = (3.0e-6, -1.5e-6, 4.0e-6)    # body FRD

    def __post_init__(self) -> None:
        _check_sensor("mag", rate_hz=self.rate_hz, latency_s=self.latency_s, noise_T=self.noise_T)
        if not -180.0 <= self.declination_deg <= 180.0:
            raise ValueError(f"sensors.mag.declination_deg must be in [-180, 180], got {self.declination_deg!r}")
        if not -90.0 <= self.inclination_deg <= 90.0:
            raise ValueError(f"sensors.mag.inclination_deg must be in [-90, 90], got {self.inclination_deg!r}")
        if not (math.isfinite(self.intensity_T) and 0.0 < self.intensity_T <= 1e-3):
            raise ValueError(f"sensors.mag.intensity_T must be in (0, 1e-3] T (the Earth's is 2.2e-5 .. 6.7e-5), "
                             f"got {self.intensity_T!r}")
        if not all(math.isfinite(v) for v in self.hard_iron_T):
            raise ValueError("sensors.mag.hard_iron_T must be 3 finite numbers")


@dataclass(frozen=True)
class BaroParams:
    """A barometer reading the standard atmosphere's pressure at its altitude (``sim.sensors.baro``)."""

    rate_hz: float = 50.0
    latency_s: float = 0.0
    noise_m: float = 0.1                               # white noise, as altitude
    drift_m_rthz: float = 0.01                         # random walk of the altitude offset [m/sqrt(s)]
    ground_effect_pa: float = 6.0                      # pressure rise at hover thrust on the ground
    ground_effect_height_m: float = 1.0                # where it has faded to nothing

    def __post_init__(self) -> None:
        _check_sensor("baro", **{f.name: getattr(self, f.name) for f in dataclasses.fields(self)})
        if not self.ground_effect_height_m > 0:
            raise ValueError(f"sensors.baro.ground_effect_height_m must be > 0, got {self.ground_effect_height_m!r}")


@dataclass(frozen=True)
class GpsParams:
    """A GPS receiver (``sim.sensors.gps``): WGS-84 position with time-correlated noise, velocity, fix, satellites."""

    rate_hz: float = 5.0
    latency_s: float = 0.15
    eph_m: float = 0.8                                 # horizontal accuracy: the RMS of the horizontal error
    epv_m: float = 1.2                                 # vertical: the standard deviation of the altitude error
    correlation_time_s: float = 30.0                   # of the position error (first-order Gauss-Markov)
    velocity_noise_mps: float = 0.1                    # white, per axis
    satellites: int = 12

    def __post_init__(self) -> None:
        _check_sensor("gps", eph_m=self.eph_m, epv_m=self.epv_m, velocity_noise_mps=self.velocity_noise_mps)
        if not (math.isfinite(self.rate_hz) and 0.0 < self.rate_hz <= 20.0):
            raise ValueError(f"sensors.gps.rate_hz must be in (0, 20] (receivers give 1 .. 10 Hz), got "
                             f"{self.rate_hz!r}")
        if not (math.isfinite(self.latency_s) and 0.0 <= self.latency_s <= 1.0):
            raise ValueError(f"sensors.gps.latency_s must be in [0, 1] s, got {self.latency_s!r}")
        if not (math.isfinite(self.correlation_time_s) and self.correlation_time_s > 0):
            raise ValueError(f"sensors.gps.correlation_time_s must be > 0, got {self.correlation_time_s!r}")
        if not 0 <= self.satellites <= 64:
            raise ValueError(f"sensors.gps.satellites must be 0 .. 64, got {self.satellites!r}")


@dataclass(frozen=True)
class SensorParams:
    """The raw sensors (``sim.sensors``): one seed for all of them, each sensor with its own rate and latency."""

    seed: int = 0
    imu: ImuParams = field(default_factory=ImuParams)
    mag: MagParams = field(default_factory=MagParams)
    baro: BaroParams = field(default_factory=BaroParams)
    gps: GpsParams = field(default_factory=GpsParams)


@dataclass(frozen=True)
class VehicleParams(Airframe):
    """The true vehicle: what the physics flies (the flight controller never sees this, only its own airframe)."""

    drag: Drag = field(default_factory=Drag)
    ground: Ground = field(default_factory=Ground)
    battery: BatteryParams = field(default_factory=BatteryParams)
    sensors: SensorParams = field(default_factory=SensorParams)


DEFAULT_VEHICLE_FILE = "hexacopter.toml"


def default_vehicle_path() -> Path:
    return Path(__file__).resolve().parent / "data" / DEFAULT_VEHICLE_FILE


def load_vehicle(path: str | Path | None = None) -> VehicleParams:
    """Load vehicle parameters; ``None`` loads the shipped ``hexacopter.toml`` (Table 1 defaults)."""
    source = default_vehicle_path() if path is None else Path(path)
    return from_dict(VehicleParams, load_toml(source), where=str(source))
